"""A run's configuration: :class:`TrainConfig` (every hyperparameter, saved as ``config.json``),
reading it back (:func:`load_config`) and building the agent it describes (:func:`agent_from_config`)."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from leo_tutorial.agent import Agent
    from leo_tutorial.networks.presets import Preset

FP32_WORDS = ("fp32", "none")
LEO_MISS_RULES = ("terminal", "bootstrap")  #: values of ``TrainConfig.leo_miss``  #: values of ``TrainConfig.autocast`` that mean no autocast (fp32)


@dataclasses.dataclass
class TrainConfig:
    """Every hyperparameter of a run.

    Defaults: the authors' training protocol (their code, ``hmhuy2000/LEO``; item by item, with
    the probes that chose it, in ``results/fidelity/README.md``) at the ``cpu-film`` network
    preset: Adam with weight decay 1e-5, every gradient element clamped to +-1, the strict margin
    averaged over the whole batch, a missed LEO goal bootstrapping from the reset observation, and
    each agent's exploration (:func:`protocol_exploration`) and learning rate (:func:`protocol_lr`).
    What differs from the authors: the networks (the preset's sizes, 64 x 64 heightmaps) and, for
    the agents that learn from demonstrations, the learning rate (the preset's 1e-3 where the
    authors use 1e-4: at 1e-4 the course's small networks learn more slowly, probe P8 against P7).
    A run's ``config.json`` holds the values it trained with, exploration included
    (:meth:`resolved`); one written before a field existed reads as it was trained
    (:data:`LEGACY_DEFAULTS`).
    """

    task: str = "HB1"
    agent: str = "leo-sdqfd"  # dqn | sdqfd | leo-dqn | leo-sdqfd | hdqn | hsdqfd
    demos: int | None = None  # expert episodes; None = paper (LEO 5/15/25, baselines 100)
    abstractor: str = "true"  # invariant | cnn | true (perfect classifier)
    abstractor_path: str | None = None  # checkpoint for invariant / cnn
    outlier_detector: str | None = None  # detector file (abstractor/detector.py) for the learned abstractor, or None
    hdqn_reward: str = "modified"  # original | modified (h-DQN top-level reward)
    pretrain_updates: int = 1000  # h-DQN: updates of the bottom on random goals first
    seed: int = 0
    preset: str = "cpu-film"  # network preset (networks.DEFAULT_PRESET: sizes, lr, gamma 0.95, batch 16)
    heightmap_size: int | None = None  # overrides of the preset's image sizes (pixels)
    patch_size: int | None = None
    in_hand_size: int | None = None
    equivariant: bool = True
    autocast: str | None = dataclasses.field(  # "bfloat16" | "fp32" (or "none"); None = the preset's
        default=None, metadata={"flag_type": str})  # on the CLI "none" means fp32, not "the preset's"
    threads: int | None = None  # torch threads; None = the preset's (cpu: 2). Use 1 per run when
    #                             several runs share the cores: oversubscribed threads spin and crawl
    updates: int = 10_000  # training steps as the paper counts them (one per vector step)
    n_envs: int = 5
    max_steps: int | None = None  # actions per episode; None = the task's (10 or 20)
    target_update: int = 100
    eval_every: int = 500
    eval_episodes: int = 100
    eval_seed: int = 1_000_000  # eval episode i uses env seed eval_seed + i
    epsilon_start: float | None = None  # exploration: linear from start to end ... None: the
    epsilon_end: float | None = None  #     agent's protocol value (:func:`protocol_exploration`)
    epsilon_decay_updates: int | None = None  # ... over this many updates (None: half the run)
    epsilon_decay_episodes: int | None = None  # ... or over this many training episodes, counted over
    #                                            all envs (the authors' unit: DQN-0 and LEO-DQN-0 decay
    #                                            0.5 -> 0.01 over 3,000 episodes); replaces the above
    lr: float | None = None  # Adam's learning rate; None = the preset's (cpu-film 1e-3; the authors 1e-4),
    #                          except that ``train`` gives DQN, LEO-DQN and h-DQN the authors' 1e-4
    #                          (:func:`protocol_lr`)
    weight_decay: float | None = 1e-5  # Adam's L2 weight decay (the authors'); None = the preset's (0)
    grad_clamp: float | None = 1.0  # clamp each gradient element to [-c, c] (the authors' 1); 0 = off,
    #                                 None = the preset's (off)
    margin_average: str | None = "batch"  # "expert" | "batch": the strict margin's mean (Preset
    #                                       docstring; "batch" is the authors'); None = the preset's
    leo_miss: str = "bootstrap"  # LEO's transition on a missed goal: "bootstrap" (the authors' code:
    #                              done = 0 and the next state is the reset observation, so
    #                              y = -1 + gamma * max Q(s_reset)) | "terminal" (done = 1, the paper's
    #                              R_g read as terminal)
    lr_end: float | None = None  # Adam's lr falls linearly from the preset's lr to this ...
    lr_decay_start: int | None = None  # ... from this update to the last one (None: half the run).
    #                                    None = constant lr, the paper's and the authors' (1e-4 there)
    buffer_size: int = 100_000
    checkpoint_every: int = 500
    snapshot_every: int | None = None  # also keep the agent's weights (no replay, no optimiser; about
    #                                    a quarter of state.pt) every N updates in snapshots/step_<N>.pt,
    #                                    never deleted: for evaluating several points of a run later
    async_envs: bool = False  # step the envs in a worker process while the update runs (envpool.py);
    #                           the update then learns from transitions up to the previous step
    out: str = "runs/run"
    progress: bool = True

    def validate(self) -> None:
        from leo_tutorial.env import TASK_NAMES
        from leo_tutorial.names import ABSTRACTOR_KINDS, AGENT_NAMES, HDQN_REWARDS

        if self.task.upper() not in TASK_NAMES:
            raise ValueError(f"task={self.task!r}: choose one of {list(TASK_NAMES)}")
        if self.agent not in AGENT_NAMES:
            raise ValueError(f"unknown agent {self.agent!r}; choose one of {list(AGENT_NAMES)}")
        if self.abstractor not in ABSTRACTOR_KINDS:
            raise ValueError(f"abstractor={self.abstractor!r}: choose one of {list(ABSTRACTOR_KINDS)}")
        if self.hdqn_reward not in HDQN_REWARDS:
            raise ValueError(f"hdqn_reward={self.hdqn_reward!r}: choose one of {list(HDQN_REWARDS)}")
        for name in ("updates", "n_envs", "target_update", "eval_every", "eval_episodes", "buffer_size",
                     "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r} must be a positive int")
        if self.lr_end is not None and (isinstance(self.lr_end, bool) or not isinstance(self.lr_end, (int, float))
                                        or not self.lr_end > 0):
            raise ValueError(f"lr_end={self.lr_end!r} must be a positive float (Adam's final learning rate), "
                             "or None for a constant one")
        if self.lr_decay_start is not None and (isinstance(self.lr_decay_start, bool)
                                                or not isinstance(self.lr_decay_start, int)
                                                or not 0 <= self.lr_decay_start < self.updates):
            raise ValueError(f"lr_decay_start={self.lr_decay_start!r} must be an int in [0, updates={self.updates})"
                             " (the update where the lr starts to fall), or None for half the run")
        for name in ("epsilon_decay_updates", "epsilon_decay_episodes"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"{name}={value!r} must be a positive int, or None")
        if self.snapshot_every is not None and (isinstance(self.snapshot_every, bool)
                                                or not isinstance(self.snapshot_every, int) or self.snapshot_every < 1):
            raise ValueError(f"snapshot_every={self.snapshot_every!r} must be a positive int (updates), or None")
        for name, positive in (("lr", True), ("weight_decay", False), ("grad_clamp", False)):
            value = getattr(self, name)
            if value is None:
                continue
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not (value > 0 if positive else value >= 0)):
                raise ValueError(f"{name}={value!r} must be a {'positive' if positive else 'non-negative'} "
                                 "float, or None for the preset's")
        if self.margin_average not in (None, "expert", "batch"):
            raise ValueError(f"margin_average={self.margin_average!r}: use 'expert', 'batch' or None (the preset's)")
        if self.leo_miss not in LEO_MISS_RULES:
            raise ValueError(f"leo_miss={self.leo_miss!r}: choose one of {list(LEO_MISS_RULES)}")
        for name in ("epsilon_start", "epsilon_end"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise ValueError(f"{name}={value!r} must be a float in [0, 1], or None for the agent's protocol value")
        start, end, _, _ = self.exploration()
        if not 0.0 <= end <= start <= 1.0:
            raise ValueError(f"need 0 <= epsilon_end ({end}) <= epsilon_start ({start}) <= 1")

    def network_preset(self) -> Preset:
        """The network preset with this config's image-size overrides applied."""
        from leo_tutorial.networks import get_preset

        preset = get_preset(self.preset)
        overrides = {k: getattr(self, k) for k in ("heightmap_size", "patch_size", "in_hand_size")
                     if getattr(self, k) is not None}
        if self.threads is not None:
            overrides["torch_threads"] = self.threads
        for name in ("lr", "weight_decay", "margin_average"):
            if getattr(self, name) is not None:
                overrides[name] = getattr(self, name)
        if self.grad_clamp is not None:
            overrides["grad_clamp"] = float(self.grad_clamp) if self.grad_clamp > 0 else None
        if self.autocast is not None:
            if self.autocast not in ("bfloat16", *FP32_WORDS):
                raise ValueError(f"autocast={self.autocast!r}: use 'bfloat16', or 'fp32' (also 'none': no "
                                 "autocast), or leave it None for the preset's")
            overrides["autocast_dtype"] = None if self.autocast in FP32_WORDS else self.autocast
        return dataclasses.replace(preset, **overrides) if overrides else preset

    def learning_rate(self, step: int) -> float:
        """Adam's lr for update ``step``: the config's ``lr`` (None: the preset's), constant without ``lr_end``; with it,
        constant until ``lr_decay_start`` (default: half the run), then linear to ``lr_end`` at
        the last update. A course choice against the late wobble of HB4's success with our
        lr 1e-3 (the authors keep 1e-4 constant, for networks ~250x larger)."""
        lr = self.network_preset().lr
        if self.lr_end is None:
            return lr
        start = self.updates // 2 if self.lr_decay_start is None else self.lr_decay_start
        fraction = min(max(step - start, 0) / max(self.updates - start, 1), 1.0)
        return lr + fraction * (self.lr_end - lr)

    def exploration(self) -> tuple[float, float, int | None, int | None]:
        """``(epsilon_start, epsilon_end, epsilon_decay_updates, epsilon_decay_episodes)`` of this run:
        the fields given, and for those left None the agent's protocol (:func:`protocol_exploration`).
        The protocol's decay in episodes applies only when the whole schedule is left to it (no start,
        end or decay given)."""
        start, end, episodes = protocol_exploration(self.agent, self.demos)
        whole = all(getattr(self, k) is None for k in ("epsilon_start", "epsilon_end", "epsilon_decay_updates",
                                                       "epsilon_decay_episodes"))
        return (start if self.epsilon_start is None else float(self.epsilon_start),
                end if self.epsilon_end is None else float(self.epsilon_end),
                self.epsilon_decay_updates, episodes if whole else self.epsilon_decay_episodes)

    def resolved(self) -> TrainConfig:
        """This config with the protocol it means written out: the exploration, and the learning rate
        of the agents without demonstrations (:func:`protocol_lr`) where ``lr`` is None. ``train``
        saves this as the run's ``config.json``, so a run reads the same whatever later defaults say
        (there ``lr`` None always means the preset's)."""
        start, end, updates, episodes = self.exploration()
        lr = protocol_lr(self.agent) if self.lr is None else self.lr
        return dataclasses.replace(self, epsilon_start=start, epsilon_end=end, epsilon_decay_updates=updates,
                                   epsilon_decay_episodes=episodes, lr=lr)

    def epsilon(self, step: int, start_at: int = 0, episodes: int = 0) -> float:
        """Exploration rate at update ``step``: linear decay beginning at ``start_at``; with
        ``epsilon_decay_episodes``, linear in ``episodes`` (training episodes ended so far) instead."""
        start, end, decay_updates, decay_episodes = self.exploration()
        if decay_episodes:
            fraction = min(max(episodes, 0) / decay_episodes, 1.0)
            return start + fraction * (end - start)
        decay = decay_updates or max(self.updates // 2, 1)
        fraction = min(max(step - start_at, 0) / decay, 1.0)
        return start + fraction * (end - start)


DEMO_SEED_OFFSET = 777  # expert episodes use planner seed = seed + this (never an env seed)


def load_config(run_dir: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` of the run in ``run_dir`` (its ``config.json``)."""
    data = json.loads((Path(run_dir) / "config.json").read_text())
    return TrainConfig(**{**LEGACY_DEFAULTS, **data})


#: What a ``config.json`` written before a field existed meant by its absence: the values runs
#: were trained with then, so an old run folder resumes and evaluates exactly as it was trained
#: even where today's defaults differ.
LEGACY_DEFAULTS = {"lr": None, "weight_decay": None, "grad_clamp": None, "margin_average": None,
                   "leo_miss": "terminal", "epsilon_decay_episodes": None}


def _without_demos(agent: str) -> bool:
    """True for the agents the protocol treats as learning without demonstrations (DQN, LEO-DQN,
    h-DQN); ValueError naming the choices for an unknown agent."""
    from leo_tutorial.names import AGENT_NAMES

    if agent not in AGENT_NAMES:
        raise ValueError(f"unknown agent {agent!r}; choose one of {list(AGENT_NAMES)}")
    return agent in ("dqn", "leo-dqn", "hdqn")


def protocol_lr(agent: str) -> float | None:
    """The learning rate ``train`` gives ``agent`` when the config leaves ``lr`` None: the authors'
    1e-4 for the agents without demonstrations (DQN, LEO-DQN, h-DQN), None (the preset's; cpu-film
    1e-3) for those that learn from them.

    Why two rates: at 1e-3 LEO-DQN-0's pick map flattens to one value within a few hundred updates,
    before a grasp is learned (probe P4: -9.17 on every pixel, the bootstrapped miss's fixed point on
    its way down, and never a success), while at 1e-4 it learns the first goals (P18). The margin loss
    keeps the SDQfD family's maps shaped by the demonstrations, and there 1e-3 learned faster than
    1e-4 (P7 against P8): ``results/fidelity/README.md``."""
    return 1e-4 if _without_demos(agent) else None


def protocol_exploration(agent: str, demos: int | None = None) -> tuple[float, float, int | None]:
    """The authors' exploration for ``agent`` (their ``main_goal.py`` and run parameters):
    ``(epsilon_start, epsilon_end, decay_episodes)``; decay_episodes None means constant.

    * LEO-SDQfD: epsilon 0 (the margin loss on the demonstrations steers it from the start);
    * SDQfD with LEO's few demonstrations (fewer than the paper's 100): 0.01; SDQfD-100: 0;
    * DQN, LEO-DQN and h-DQN (no demonstrations to imitate): 0.5 -> 0.01 over 3,000 training
      episodes, then 0.01; h-SDQfD as SDQfD.

    ``demos`` None means the paper's number for the agent (``agent.default_demos``: LEO 5-25,
    the baselines 100)."""
    if _without_demos(agent):
        return 0.5, 0.01, 3000
    if agent == "leo-sdqfd":
        return 0.0, 0.0, None
    few = demos is not None and demos < 100  # the baselines' paper default is 100
    return (0.01, 0.01, None) if few else (0.0, 0.0, None)


def agent_from_config(config: TrainConfig, preset: Preset | None = None) -> Agent:
    """The untrained agent a run of ``config`` trains (``agent.make_agent`` with the config's
    agent, task, networks, demos, abstractor, h-DQN reward and outlier detector). ``preset``:
    the network preset to build it with (default ``config.network_preset()``)."""
    from leo_tutorial.agent import make_agent

    return make_agent(config.agent, config.task, config.network_preset() if preset is None else preset,
                      config.demos, config.abstractor, config.abstractor_path, config.hdqn_reward,
                      config.equivariant, outlier_detector=config.outlier_detector)
