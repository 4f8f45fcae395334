"""Off the expert's path: scenes the expert never shows, and an abstractor that says so.

The state abstractor C(s) is trained on expert states only. A learning agent soon builds
scenes the expert never made (a cube on the wrong cube, a brick on the ground beside a
stack), and a classifier has to answer *something* for them; on HB4 the first course
abstractor was right on 99.8 % of held-out expert states but on only 31 % of the states a
trained agent visited. LEO then rewards goals reached on wrong labels. The paper names this
as its limitation ("the state abstractor cannot currently handle outliers") and future work.

Two pieces, here:

* :func:`penultimate_features` / :func:`hidden_and_logits`, :func:`energy_scores`,
  :func:`label_report` and :func:`agreement_report`: what an abstractor says on scenes off the
  expert's path, graded against their true abstract states.
* :class:`MahalanobisDetector`: a calibrated outlier score on the abstractor's penultimate
  features (Lee et al. 2018, "A simple unified framework for detecting out-of-distribution
  samples"): one Gaussian per class with a shared covariance, fitted on expert states; the
  score of a scene is its smallest squared Mahalanobis distance to a class mean. The threshold
  is the ``quantile`` of the scores of *held-out expert states*, so about ``1 - quantile`` of
  expert states are flagged, whatever the scale of the features. A flagged scene gets the
  abstractor's outlier class 2N - 2, "nothing built": it never counts as reaching a goal
  (goals are at most 2N - 3), so LEO treats entering it as a missed goal and resets the
  environment, the remedy the paper proposes (:func:`predict_with_detector`; files:
  :func:`save_detector` / :func:`load_detector`).

No expert label of an off-path scene is used to fit anything: the detector sees expert states
only, and the true labels of perturbed scenes only grade it.

The off-path scenes themselves are made in :mod:`leo_tutorial.abstractor.scenes`:
``perturbed_scenes`` (from a random state of an expert episode, a few random pick / place
actions of the kind a learning agent takes, each scene with the env's hand-coded abstract state,
used here only to *measure*), and, beyond the paper and marked as such wherever used,
``near_miss_scenes``: training scenes *next to* the expert's path. The expert's own action with
a small error (a few pixels, a rotation step or two), as a nearly trained agent makes them, then
the expert's next action; each scene labelled by the task's success checks (the same hand-coded
checks that define the expert's demonstrations). On HB4 most of the abstractor's errors on a
trained agent's states are such near misses: a brick resting on the two cubes but off centre
reads as "brick on", which the task does not count (``results/hb4/README.md``). The paper's
classifier sees expert states only; training on these labels gives the abstractor the task's
tolerance, which expert states cannot show.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from leo_tutorial.abstractor.model import HEIGHT_UNIT, OUTLIER_THRESHOLD, Images, StateAbstractor, as_image_tensor
from leo_tutorial.atomic import atomic_write


@torch.no_grad()
def penultimate_features(abstractor: StateAbstractor, heightmaps: Images, in_hands: Images,
                         batch_size: int = 256) -> np.ndarray:
    """The abstractor's last hidden layer (B, fc[-1]) float64: the input of its output layer."""
    return hidden_and_logits(abstractor, heightmaps, in_hands, batch_size)[0]


def predict_with_detector(abstractor: StateAbstractor, detector: MahalanobisDetector, heightmaps: Images,
                          in_hands: Images, outlier_threshold: float | None = None) -> np.ndarray:
    """``abstractor.predict`` and the detector's flags from one pass of the network: (B,) int64
    labels, flagged scenes (and, as in ``predict``, scenes whose top softmax probability is below
    ``outlier_threshold``, by default the abstractor's) set to the outlier class 2N - 2."""
    threshold = OUTLIER_THRESHOLD if outlier_threshold is None else outlier_threshold
    hidden, logits = hidden_and_logits(abstractor, heightmaps, in_hands)
    labels = abstractor.labels_from_proba(torch.softmax(torch.from_numpy(logits), dim=1).numpy(), threshold)
    labels[detector.is_outlier(hidden)] = abstractor.outlier_class
    return labels


@torch.no_grad()
def hidden_and_logits(abstractor: StateAbstractor, heightmaps: Images, in_hands: Images,
                      batch_size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(last hidden layer (B, fc[-1]) float64, logits (B, n_classes) float32) in eval mode."""
    heightmaps = as_image_tensor("heightmaps", heightmaps, abstractor.heightmap_size)
    in_hands = as_image_tensor("in_hands", in_hands, abstractor.in_hand_size)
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

    def __init__(self, shrinkage: float = 0.1) -> None:
        if not 0.0 <= shrinkage <= 1.0:
            raise ValueError(f"shrinkage={shrinkage!r} must lie in [0, 1]")
        self.shrinkage = float(shrinkage)
        self.means = self.precision = self.threshold = None

    def fit(self, features: np.ndarray, labels: np.ndarray, n_classes: int) -> MahalanobisDetector:
        """Class means and the shared covariance of ``features`` (M, D) with ``labels`` (M,); returns self."""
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
        """(B,) bool: scores above the calibrated threshold."""
        if self.threshold is None:
            raise ValueError("calibrate the detector first (MahalanobisDetector.calibrate)")
        return self.score(features) > self.threshold

    def state_dict(self) -> dict:
        """The fitted arrays and settings (:meth:`from_state_dict` rebuilds the detector)."""
        return {"means": self.means, "classes": self.classes, "precision": self.precision,
                "threshold": self.threshold, "quantile": getattr(self, "quantile", None),
                "shrinkage": self.shrinkage}

    @classmethod
    def from_state_dict(cls, state: dict) -> MahalanobisDetector:
        """A detector from :meth:`state_dict`'s dict."""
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


def save_detector(detector: MahalanobisDetector, path: str | os.PathLike, **meta: object) -> Path:
    """Write a fitted, calibrated detector to ``path`` (.npz, atomically) with ``meta`` (JSON)."""
    if detector.threshold is None:
        raise ValueError("calibrate the detector before saving it")
    state = detector.state_dict()
    arrays = {k: np.asarray(v) for k, v in state.items() if v is not None}
    arrays["meta"] = np.asarray(json.dumps(meta))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: np.savez(tmp, **arrays), ".tmp.npz")
    return path


def load_detector(path: str | os.PathLike) -> MahalanobisDetector:
    """A detector written by :func:`save_detector`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no outlier detector at {str(path)!r}; fit one with "
                                "`leo abstractor fit-detector --task T --abstractor A.pt --out D.npz`")
    with np.load(path) as f:
        state = {k: f[k] for k in f.files}
    detector = MahalanobisDetector.from_state_dict({
        "means": state["means"], "classes": state["classes"], "precision": state["precision"],
        "threshold": float(state["threshold"]), "quantile": float(state["quantile"]) if "quantile" in state else None,
        "shrinkage": float(state["shrinkage"])})
    detector.meta = json.loads(str(state["meta"])) if "meta" in state else {}
    return detector


#: Seed offsets of :func:`fit_detector`'s scenes from its ``seed``: expert states to fit (+0, the
#: abstractor's own training episodes when seeds match), held-out expert states to calibrate, and the
#: near-miss scenes of each (the offsets the HB4 study used, ``studies/hb4/fit_detector.py``).
DETECTOR_SEEDS = {"fit": 0, "calibrate": 10_000, "fit_near_miss": 20_000, "calibrate_near_miss": 30_000}


def fit_detector(abstractor: StateAbstractor, task: str, samples_per_class: int = 300,
                 calibration_samples_per_class: int = 200, quantile: float = 0.99, near_miss_episodes: int = 0,
                 seed: int = 0, progress: bool = False) -> tuple[MahalanobisDetector, dict]:
    """``(detector, report)``: a :class:`MahalanobisDetector` on ``abstractor``'s penultimate
    features, fitted on the expert states of ``samples_per_class`` episodes per class of ``task``
    and calibrated at ``quantile`` on ``calibration_samples_per_class`` held-out ones (seeds
    ``seed`` + :data:`DETECTOR_SEEDS`). ``near_miss_episodes`` > 0 adds near-miss scenes to both
    (for an abstractor trained on them, ``leo abstractor train --near-miss``), so that they count
    as known. ``report``: the threshold, the scene counts and the flagged rate on the calibration
    scenes (about ``1 - quantile`` by construction)."""
    from leo_tutorial.abstractor.data import class_dataset
    from leo_tutorial.abstractor.scenes import near_miss_scenes

    for name, value in (("samples_per_class", samples_per_class),
                        ("calibration_samples_per_class", calibration_samples_per_class)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r} must be a positive int (expert episodes per class)")
    if isinstance(near_miss_episodes, bool) or not isinstance(near_miss_episodes, int) or near_miss_episodes < 0:
        raise ValueError(f"near_miss_episodes={near_miss_episodes!r} must be an int >= 0")
    sizes = {"heightmap_size": abstractor.heightmap_size, "in_hand_size": abstractor.in_hand_size}

    def scenes(spc: int, expert_seed: int, near_seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts = [class_dataset(task, spc, seed=expert_seed, progress=progress, **sizes)]
        if near_miss_episodes:
            parts.append(near_miss_scenes(task, near_miss_episodes, seed=near_seed, **sizes))
        cat = lambda key: np.concatenate([part[key].astype(np.float32) for part in parts])  # noqa: E731
        return cat("heightmaps"), cat("in_hands"), np.concatenate([part["labels"] for part in parts])

    fit_h, fit_i, fit_y = scenes(samples_per_class, seed + DETECTOR_SEEDS["fit"],
                                 seed + DETECTOR_SEEDS["fit_near_miss"])
    cal_h, cal_i, _ = scenes(calibration_samples_per_class, seed + DETECTOR_SEEDS["calibrate"],
                             seed + DETECTOR_SEEDS["calibrate_near_miss"])
    detector = MahalanobisDetector().fit(penultimate_features(abstractor, fit_h, fit_i), fit_y, abstractor.n_classes)
    calibration = penultimate_features(abstractor, cal_h, cal_i)
    threshold = detector.calibrate(calibration, quantile)
    report = {"task": task, "quantile": quantile, "threshold": threshold, "seed": seed,
              "fit_scenes": int(len(fit_y)), "calibration_scenes": int(len(cal_h)),
              "near_miss_episodes": near_miss_episodes,
              "calibration_flagged_rate": float(detector.is_outlier(calibration).mean())}
    return detector, report
