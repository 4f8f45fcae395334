"""Block-world speed: `python benchmarks/env_speed.py [--quick]` prints JSON (same as `leo bench env`)."""
import argparse
import json

from leo_tutorial.env.bench import run

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--heightmap-size", type=int, default=128)
    a = ap.parse_args()
    in_hand = max(4, round(24 * a.heightmap_size / 128))
    print(json.dumps(run(quick=a.quick, heightmap_size=a.heightmap_size, in_hand_size=in_hand), indent=2))
