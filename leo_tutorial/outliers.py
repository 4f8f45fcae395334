"""Off the expert's path: scenes the expert never shows, and an abstractor that says so.

The state abstractor C(s) is trained on expert states only. A learning agent soon builds
scenes the expert never made (a cube on the wrong cube, a brick on the ground beside a
stack), and a classifier has to answer *something* for them; on HB4 the first course
abstractor was right on 99.8 % of held-out expert states but on only 31 % of the states a
trained agent visited. LEO then rewards goals reached on wrong labels. The paper names this
as its limitation ("the state abstractor cannot currently handle outliers") and future work.

Two pieces:

* :func:`perturbed_scenes`: off-path scenes made from expert ones. From a random state of an
  expert episode, a few random pick / place actions of the kind a learning agent takes (pick
  at a random pixel on an object, place at a random pixel), each followed by the true abstract
  state of the resulting scene (the env's hand-coded label, used here only to *measure*).
* :class:`MahalanobisDetector`: a calibrated outlier score on the abstractor's penultimate
  features (Lee et al. 2018, "A simple unified framework for detecting out-of-distribution
  samples"): one Gaussian per class with a shared covariance, fitted on expert states; the
  score of a scene is its smallest squared Mahalanobis distance to a class mean. The threshold
  is the ``quantile`` of the scores of *held-out expert states*, so about ``1 - quantile`` of
  expert states are flagged, whatever the scale of the features. A flagged scene gets the
  abstractor's outlier class 2N - 2, "nothing built": it never counts as reaching a goal
  (goals are at most 2N - 3), so LEO treats entering it as a missed goal and resets the
  environment, the remedy the paper proposes.

No expert label of an off-path scene is used to fit anything: the detector sees expert states
only, and the true labels of perturbed scenes only grade it.

A third piece goes beyond the paper and is marked as such wherever it is used:

* :func:`near_miss_scenes`: training scenes *next to* the expert's path. The expert's own
  action with a small error (a few pixels, a rotation step or two), as a nearly trained agent
  makes them, then the expert's next action; each scene labelled by the task's success checks
  (the same hand-coded checks that define the expert's demonstrations). On HB4 most of the
  abstractor's errors on a trained agent's states are such near misses: a brick resting on the
  two cubes but off centre reads as "brick on", which the task does not count
  (``results/hb4/README.md``). The paper's classifier sees expert states only; training on
  these labels gives the abstractor the task's tolerance, which expert states cannot show.
"""
from __future__ import annotations

import numpy as np
import torch


def perturbed_scenes(task: str, episodes: int = 100, seed: int = 0, actions_per_scene: int = 3,
                     heightmap_size: int = 64, in_hand_size: int = 12, n_rotations: int = 16,
                     progress: bool = False) -> dict:
    """Off-path scenes of ``task`` made from ``episodes`` expert episodes (see the module docstring).

    For each expert episode: restore the scene at a random step t, then take
    ``actions_per_scene`` random actions -- empty gripper: pick at a random pixel at least 1 cm
    above the table; holding: place at a uniformly random pixel -- each with a random rotation,
    and record every scene reached (stopping early when the episode ends).

    Returns dict of arrays: heightmaps (M, 1, S, S) f32 m, in_hands (M, 1, h, h), holding (M,),
    true_states (M,) int (the env's hand-coded abstract state), expert_state (M,) the label of
    the expert state they started from, episode (M,).
    """
    from tqdm.auto import tqdm

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be a positive int")
    rng = np.random.default_rng(seed)
    expert, env, rows = _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress)
    try:
        for e, episode in enumerate(tqdm(expert, desc=f"perturbed {task}", disable=not progress)):
            t = int(rng.integers(0, len(episode.actions)))
            obs, info = env.reset(options={"poses": episode.start_poses})
            for action in episode.actions[:t]:
                obs, _, _, _, info = env.step(np.asarray(action))
            for _ in range(actions_per_scene):
                if int(obs["holding"]):
                    row, col = rng.integers(0, heightmap_size, 2)
                else:
                    rows_on, cols_on = np.nonzero(obs["heightmap"][0] > 0.01)
                    if len(rows_on) == 0:
                        break
                    k = int(rng.integers(0, len(rows_on)))
                    row, col = rows_on[k], cols_on[k]
                action = np.array([row, col, rng.integers(0, n_rotations)], dtype=np.int64)
                obs, _, terminated, truncated, info = env.step(action)
                _record(rows, obs, info, episode.abstract_states[t], e)
                if terminated or truncated:
                    break
    finally:
        env.close()
    return _scene_arrays(rows, np.float32)


def _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress):
    """(expert episodes, an env of the same sizes, empty scene rows) for the scene makers."""
    from leo_tutorial import planner
    from leo_tutorial.env import make_env

    expert = planner.generate(task, episodes, seed=seed, progress=progress, heightmap_size=heightmap_size,
                              in_hand_size=in_hand_size)
    env = make_env(task, heightmap_size=heightmap_size, in_hand_size=in_hand_size, n_rotations=n_rotations)
    return expert, env, {k: [] for k in ("heightmaps", "in_hands", "holding", "true_states", "expert_state",
                                         "episode")}


def _record(rows: dict, obs: dict, info: dict, expert_state: int, episode: int) -> None:
    """Append one scene to ``rows`` (keys as :func:`perturbed_scenes` returns them)."""
    for key, value in (("heightmaps", obs["heightmap"]), ("in_hands", obs["in_hand"]),
                       ("holding", obs["holding"]), ("true_states", info["abstract_state"]),
                       ("expert_state", expert_state), ("episode", episode)):
        rows[key].append(value)


def _scene_arrays(rows: dict, image_dtype) -> dict:
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["heightmaps"] = out["heightmaps"].astype(image_dtype)
    out["in_hands"] = out["in_hands"].astype(image_dtype)
    out["true_states"] = out["true_states"].astype(np.int64)
    return out


def near_miss_scenes(task: str, episodes: int = 500, seed: int = 0, branches: int = 2,
                     follow: int = 1, max_offset_px: int = 4, max_rotation_steps: int = 2,
                     heightmap_size: int = 64, in_hand_size: int = 12, n_rotations: int = 16,
                     progress: bool = False) -> dict:
    """Near-miss scenes of ``task``, labelled by the env's true abstract state (a course
    extension, see the module docstring).

    For each of ``episodes`` expert episodes (``planner.generate(task, episodes, seed)``) and
    each of ``branches`` random steps t: restore the scene before step t, take the expert's
    action t with an error (row and column offsets uniform in [-max_offset_px, max_offset_px],
    rotation offset uniform in [-max_rotation_steps, max_rotation_steps], not all zero; clipped
    to the image), then ``follow`` more expert actions as recorded (now possibly aimed at the
    wrong place), recording every scene reached until the episode ends.

    Returns dict of arrays: heightmaps (M, 1, S, S) float16 m, in_hands (M, 1, h, h) float16,
    holding (M,), labels (M,) int (true abstract state), expert_state (M,) (the label the
    expert's exact action would have reached), episode (M,) int (expert episode index, for
    splits). Same arguments, same scenes.
    """
    from tqdm.auto import tqdm

    for name, value, low in (("episodes", episodes, 1), ("branches", branches, 1), ("follow", follow, 0),
                             ("max_offset_px", max_offset_px, 0), ("max_rotation_steps", max_rotation_steps, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name}={value!r} must be an int >= {low}")
    if max_offset_px == 0 and max_rotation_steps == 0:
        raise ValueError("max_offset_px=0 and max_rotation_steps=0 leave no error to make; raise one of them")
    rng = np.random.default_rng(seed)
    expert, env, rows = _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress)
    try:
        for e, episode in enumerate(tqdm(expert, desc=f"near misses {task}", disable=not progress)):
            for t in rng.choice(len(episode.actions), min(branches, len(episode.actions)), replace=False):
                obs, info = env.reset(options={"poses": episode.start_poses})
                for action in episode.actions[:t]:
                    obs, _, _, _, info = env.step(np.asarray(action))
                while True:
                    dr, dc = rng.integers(-max_offset_px, max_offset_px + 1, 2)
                    dk = int(rng.integers(-max_rotation_steps, max_rotation_steps + 1))
                    if dr or dc or dk:
                        break
                row, col, rot = (int(v) for v in episode.actions[t])
                noisy = np.array([np.clip(row + dr, 0, heightmap_size - 1), np.clip(col + dc, 0, heightmap_size - 1),
                                  (rot + dk) % n_rotations], dtype=np.int64)
                for k, action in enumerate([noisy, *episode.actions[t + 1:t + 1 + follow]]):
                    obs, _, terminated, truncated, info = env.step(np.asarray(action, dtype=np.int64))
                    _record(rows, obs, info, episode.abstract_states[t + 1 + k], e)
                    if terminated or truncated:
                        break
    finally:
        env.close()
    out = _scene_arrays(rows, np.float16)
    out["labels"] = out.pop("true_states")
    return out


def expert_supports(task: str) -> set[tuple[str, str, bool]]:
    """The support relations the expert ever builds in ``task``: ``(top kind, support kind,
    support on the ground)`` for each object of the finished structure (``TaskSpec.layout``) and
    each object directly under it. Everything the expert builds is a prefix of the structure,
    so a scene in which an object rests on another in any *other* relation is, by construction,
    none of the expert's states. HB4: a brick on ground cubes, a cube on a raised brick, a roof
    on raised cubes."""
    from leo_tutorial.env import get_task
    from leo_tutorial.env.tasks import HALF_EXTENTS

    layout = get_task(task).layout()
    relations = set()
    for kind, dx, dy, z in layout:
        bottom = z - HALF_EXTENTS[kind][2]
        for other, ox, oy, oz in layout:
            top_of_other = oz + HALF_EXTENTS[other][2]
            if abs(top_of_other - bottom) < 1e-6:
                relations.add((kind, other, oz - HALF_EXTENTS[other][2] < 1e-6))
    return relations


def wrong_stack_scenes(task: str, episodes: int = 500, seed: int = 0, stacks_per_scene: int = 2,
                       heightmap_size: int = 64, in_hand_size: int = 12, n_rotations: int = 16,
                       progress: bool = False) -> dict:
    """Scenes none of the expert's by construction, labelled from the expert's own demonstration:
    a course extension for issue #21 (HB4 from expert observations alone).

    For each expert episode: restore its first scene (everything scattered, the expert's label
    2N - 2, "nothing built"), then up to ``stacks_per_scene`` times pick a random free object A
    (nothing on it) and place it on a random other free object B (at B's centre, a pixel or two
    off, a random rotation) such that "A on B" is not one of :func:`expert_supports` (a cube on
    a brick lying on the ground, a roof on a single ground cube, ...). A scene is kept only when
    A came to rest on B (the stack the construction meant held), and gets the expert's label of
    the first scene: no object the expert's structure needs was placed where the structure puts
    it, so nothing was built. Those are the scenes a learning agent builds to fool C(s)
    (``results/hb4/README.md``).

    No task check labels any scene: the label is the expert episode's, and the simulator only
    renders and tells whether the placed object stayed on its support. Same arguments, same scenes.

    Returns dict: heightmaps (M, 1, S, S) float16 m, in_hands (M, 1, h, h) float16, holding (M,),
    labels (M,) int (the expert's label, what training uses), expert_state (M,) (the same),
    true_states (M,) (the env's hand-coded abstract state: only to measure how often the
    construction's label is right), episode (M,) int (the expert episode, for splits).
    """
    from tqdm.auto import tqdm

    from leo_tutorial.env.tasks import on_ground, on_top

    for name, value in (("episodes", episodes), ("stacks_per_scene", stacks_per_scene)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r} must be a positive int")
    allowed = expert_supports(task)
    rng = np.random.default_rng(seed)
    expert, env, rows = _expert_and_env(task, episodes, seed, heightmap_size, in_hand_size, n_rotations, progress)
    try:
        for e, episode in enumerate(tqdm(expert, desc=f"wrong stacks {task}", disable=not progress)):
            label = int(episode.abstract_states[0])
            obs, _ = env.reset(options={"poses": episode.start_poses})
            for _ in range(stacks_per_scene):
                objs = {o.index: o for o in env.scene.object_states()}
                free = [o for o in objs.values() if not any(on_top(p, o) for p in objs.values() if p is not o)]
                pairs = [(a, b) for a in free for b in free if a is not b
                         and (a.kind, b.kind, on_ground(b)) not in allowed]
                if not pairs:
                    break
                a, b = pairs[int(rng.integers(len(pairs)))]
                row, col = env.camera.world_to_pixel(a.position[0], a.position[1])
                obs, _, terminated, truncated, info = env.step(np.array([row, col, env.angle_to_rotation(a.yaw)]))
                if not obs["holding"] or terminated or truncated:
                    break
                row, col = env.camera.world_to_pixel(b.position[0], b.position[1])
                row, col = (int(np.clip(v + rng.integers(-1, 2), 0, heightmap_size - 1)) for v in (row, col))
                obs, _, terminated, truncated, info = env.step(np.array([row, col, rng.integers(n_rotations)]))
                after = {o.index: o for o in env.scene.object_states()}
                if a.index not in after or not on_top(after[a.index], after[b.index]):
                    break  # the stack did not hold: what the scene is now is not known by construction
                _record(rows, obs, info, label, e)  # true_states: the task check's, to measure only
                if terminated or truncated:
                    break
    finally:
        env.close()
    out = _scene_arrays(rows, np.float16)
    out["labels"] = out["expert_state"].astype(np.int64)
    return out


@torch.no_grad()
def penultimate_features(abstractor, heightmaps, in_hands, batch_size: int = 256) -> np.ndarray:
    """The abstractor's last hidden layer (B, fc[-1]) float64: the input of its output layer."""
    return hidden_and_logits(abstractor, heightmaps, in_hands, batch_size)[0]


def predict_with_detector(abstractor, detector, heightmaps, in_hands, outlier_threshold=None) -> np.ndarray:
    """``abstractor.predict`` and the detector's flags from one pass of the network: (B,) int64
    labels, flagged scenes (and, as in ``predict``, scenes whose top softmax probability is below
    ``outlier_threshold``, by default the abstractor's) set to the outlier class 2N - 2."""
    from leo_tutorial.abstractor import OUTLIER_THRESHOLD

    threshold = OUTLIER_THRESHOLD if outlier_threshold is None else outlier_threshold
    hidden, logits = hidden_and_logits(abstractor, heightmaps, in_hands)
    labels = abstractor.labels_from_proba(torch.softmax(torch.from_numpy(logits), dim=1).numpy(), threshold)
    labels[detector.is_outlier(hidden)] = abstractor.outlier_class
    return labels


@torch.no_grad()
def hidden_and_logits(abstractor, heightmaps, in_hands, batch_size: int = 256):
    """(last hidden layer (B, fc[-1]) float64, logits (B, n_classes) float32) in eval mode."""
    from leo_tutorial.abstractor import HEIGHT_UNIT, _as_tensor

    heightmaps = _as_tensor("heightmaps", heightmaps, abstractor.heightmap_size)
    in_hands = _as_tensor("in_hands", in_hands, abstractor.in_hand_size)
    was_training = abstractor.training
    abstractor.eval()
    hidden, logits = [], []
    try:
        for i in range(0, heightmaps.shape[0], batch_size):
            h = torch.cat([abstractor.heightmap_encoder(heightmaps[i:i + batch_size] / HEIGHT_UNIT),
                           abstractor.in_hand_encoder(in_hands[i:i + batch_size] / HEIGHT_UNIT)], dim=1)
            h = abstractor.head[:-1](h)
            hidden.append(h.double())
            logits.append(abstractor.head[-1](h))
    finally:
        abstractor.train(was_training)
    if not hidden:
        return np.zeros((0, abstractor.widths["fc"][-1])), np.zeros((0, abstractor.n_classes), np.float32)
    return torch.cat(hidden).numpy(), torch.cat(logits).numpy()


def energy_scores(logits: np.ndarray) -> np.ndarray:
    """(B,) the free energy ``-logsumexp(logits)`` of each scene (Liu et al. 2020, "Energy-based
    out-of-distribution detection"): low where the classifier's evidence for some class is strong,
    high on scenes unlike its training data. ``logits`` (B, n_classes) from :func:`hidden_and_logits`."""
    logits = np.asarray(logits, np.float64)
    if logits.ndim != 2:
        raise ValueError(f"logits must be (B, n_classes); got shape {logits.shape}")
    top = logits.max(axis=1, keepdims=True) if len(logits) else np.zeros((0, 1))
    return -(top[:, 0] + np.log(np.exp(logits - top).sum(axis=1)))


def label_report(labels: np.ndarray, true_states: np.ndarray, outlier_class: int) -> dict:
    """How an abstract-state source's ``labels`` (B,) compare with the true abstract states (B,).

    ``agreement``: labels equal to the truth. ``false_progress``: labels closer to the goal than
    the truth (smaller, and not the outlier class): the errors that hand LEO undeserved goal
    rewards. ``false_reset``: scenes called "nothing built" (the outlier class) that are
    something else: LEO resets there and loses the episode's progress, which costs time but
    teaches nothing wrong. All three are fractions of all scenes."""
    labels, true_states = np.asarray(labels), np.asarray(true_states)
    if labels.shape != true_states.shape:
        raise ValueError(f"labels {labels.shape} and true_states {true_states.shape} must have one entry per scene")
    outlier = labels == outlier_class
    n = max(len(labels), 1)
    return {"scenes": int(len(labels)), "agreement": float((labels == true_states).sum() / n),
            "false_progress": float(((labels < true_states) & ~outlier).sum() / n),
            "false_reset": float((outlier & (true_states != outlier_class)).sum() / n)}


class MahalanobisDetector:
    """Class-conditional Gaussian outlier score on the abstractor's penultimate features.

    ``fit(features, labels, n_classes)`` estimates the class means and one shared covariance
    (with ``shrinkage`` toward its diagonal, so a class with few samples or a dead feature does
    not make it singular); ``calibrate(features, quantile)`` sets the threshold at that quantile
    of held-out expert scores; ``score(features)`` (B,) and ``is_outlier(features)`` (B,) bool.
    """

    def __init__(self, shrinkage: float = 0.1):
        if not 0.0 <= shrinkage <= 1.0:
            raise ValueError(f"shrinkage={shrinkage!r} must lie in [0, 1]")
        self.shrinkage = float(shrinkage)
        self.means = self.precision = self.threshold = None

    def fit(self, features: np.ndarray, labels: np.ndarray, n_classes: int) -> "MahalanobisDetector":
        features, labels = np.asarray(features, np.float64), np.asarray(labels, np.int64)
        if features.ndim != 2 or len(features) != len(labels):
            raise ValueError(f"features must be (M, D) with one label each; got {features.shape} and {labels.shape}")
        present = [c for c in range(n_classes) if (labels == c).any()]
        self.means = np.stack([features[labels == c].mean(axis=0) for c in present])
        self.classes = np.asarray(present)
        centred = features - self.means[np.searchsorted(self.classes, labels)]
        cov = centred.T @ centred / max(len(features) - 1, 1)
        cov = (1 - self.shrinkage) * cov + self.shrinkage * np.diag(np.diag(cov)) + 1e-6 * np.eye(cov.shape[0])
        self.precision = np.linalg.inv(cov)
        return self

    def score(self, features: np.ndarray) -> np.ndarray:
        """(B,) the smallest squared Mahalanobis distance of each feature vector to a class mean."""
        if self.means is None:
            raise ValueError("fit the detector first (MahalanobisDetector.fit)")
        d = np.asarray(features, np.float64)[:, None, :] - self.means[None]  # (B, C, D)
        return np.einsum("bcd,de,bce->bc", d, self.precision, d).min(axis=1)

    def calibrate(self, features: np.ndarray, quantile: float = 0.99) -> float:
        """Set (and return) the threshold: the ``quantile`` of the scores of held-out expert states."""
        if not 0.0 < quantile < 1.0:
            raise ValueError(f"quantile={quantile!r} must lie in (0, 1)")
        self.threshold = float(np.quantile(self.score(features), quantile))
        self.quantile = float(quantile)
        return self.threshold

    def is_outlier(self, features: np.ndarray) -> np.ndarray:
        if self.threshold is None:
            raise ValueError("calibrate the detector first (MahalanobisDetector.calibrate)")
        return self.score(features) > self.threshold

    def state_dict(self) -> dict:
        return {"means": self.means, "classes": self.classes, "precision": self.precision,
                "threshold": self.threshold, "quantile": getattr(self, "quantile", None),
                "shrinkage": self.shrinkage}

    @classmethod
    def from_state_dict(cls, state: dict) -> "MahalanobisDetector":
        detector = cls(state["shrinkage"])
        detector.means, detector.classes = np.asarray(state["means"]), np.asarray(state["classes"])
        detector.precision, detector.threshold = np.asarray(state["precision"]), state["threshold"]
        if state.get("quantile") is not None:
            detector.quantile = state["quantile"]
        return detector


def agreement_report(predicted: np.ndarray, true_states: np.ndarray, flagged: np.ndarray | None = None,
                     outlier_class: int | None = None) -> dict:
    """How often the abstractor's labels match the true abstract states.

    ``agreement``: all scenes; ``wrong_ahead_rate``: scenes labelled closer to the goal than
    they are (the errors that hand out undeserved goal rewards). With ``flagged`` (B,) bool
    also ``flagged_rate``, ``agreement_unflagged`` and ``false_progress_rate`` (unflagged and
    wrong ahead); with ``outlier_class`` too, ``agreement_acted_on``: agreement of the labels
    LEO acts on, flagged scenes counted as ``outlier_class``.
    """
    predicted, true_states = np.asarray(predicted), np.asarray(true_states)
    out = {"scenes": int(len(true_states)), "agreement": float((predicted == true_states).mean())}
    wrong_ahead = (predicted != true_states) & (predicted < true_states)
    out["wrong_ahead_rate"] = float(wrong_ahead.mean())
    if flagged is not None:
        flagged = np.asarray(flagged, bool)
        keep = ~flagged
        out["flagged_rate"] = float(flagged.mean())
        out["agreement_unflagged"] = float((predicted[keep] == true_states[keep]).mean()) if keep.any() else None
        out["false_progress_rate"] = float((wrong_ahead & keep).mean())
        if outlier_class is not None:  # the label LEO acts on: flagged scenes get 2N - 2
            acted = np.where(flagged, outlier_class, predicted)
            out["agreement_acted_on"] = float((acted == true_states).mean())
    return out


def save_detector(detector: MahalanobisDetector, path, **meta) -> Path:
    """Write a fitted, calibrated detector to ``path`` (.npz, atomically) with ``meta`` (JSON)."""
    import json
    from pathlib import Path

    from leo_tutorial.atomic import atomic_write

    if detector.threshold is None:
        raise ValueError("calibrate the detector before saving it")
    state = detector.state_dict()
    arrays = {k: np.asarray(v) for k, v in state.items() if v is not None}
    arrays["meta"] = np.asarray(json.dumps(meta))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: np.savez(tmp, **arrays), ".tmp.npz")
    return path


def load_detector(path) -> MahalanobisDetector:
    """A detector written by :func:`save_detector`."""
    import json
    from pathlib import Path

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no outlier detector at {str(path)!r}; fit one with studies/outliers/measure.py")
    with np.load(path) as f:
        state = {k: f[k] for k in f.files}
    detector = MahalanobisDetector.from_state_dict({
        "means": state["means"], "classes": state["classes"], "precision": state["precision"],
        "threshold": float(state["threshold"]), "quantile": float(state["quantile"]) if "quantile" in state else None,
        "shrinkage": float(state["shrinkage"])})
    detector.meta = json.loads(str(state["meta"])) if "meta" in state else {}
    return detector
