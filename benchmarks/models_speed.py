"""Q-network speed benchmark; prints JSON. Usage: python benchmarks/models_speed.py [--quick]"""
import argparse
import json

from leo_tutorial.networks import PRESETS
from leo_tutorial.networks.bench import run

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats; paper preset: no update")
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"], choices=sorted(PRESETS))
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick, presets=tuple(args.presets)), indent=2))
