"""Summary statistics of calibration errors, each named after the convention it follows."""

from __future__ import annotations

import torch

from kcalib.geometry import PoseErrors

SUCCESS_THRESHOLDS = ((1.0, 0.025), (1.0, 0.05), (2.0, 0.05))  # (degrees, metres)


def summarize_errors(errors: PoseErrors) -> dict[str, float]:
    """Named statistics of per-sample errors (see :func:`kcalib.geometry.pose_errors`).

    Returns:
        - ``roll_deg``, ``pitch_deg``, ``yaw_deg``, ``x_m``, ``y_m``, ``z_m``: the paper's table, mean absolute error
          per axis;
        - ``mean_rotation_deg``, ``mean_translation_m``: the paper's summary, the mean of the three per-axis means;
        - ``angle_mean_deg``, ``angle_median_deg``, ``translation_mean_m``, ``translation_median_m``: LCCNet's, the
          geodesic angle and the norm of the translation error;
        - ``success_1deg_2.5cm``, ``success_1deg_5cm``, ``success_2deg_5cm``: fraction of samples under both
          thresholds (angle, norm);
        - ``samples``.

    Example:
        >>> from kcalib.geometry import pose_errors, vec_to_transform
        >>> T = vec_to_transform(torch.tensor([[0.01, 0.0, 0.0]]), torch.tensor([[0.02, 0.0, 0.0]]))
        >>> round(summarize_errors(pose_errors(T, torch.eye(4)[None]))["x_m"], 3)
        0.02
    """
    out = {
        "roll_deg": errors.roll,
        "pitch_deg": errors.pitch,
        "yaw_deg": errors.yaw,
        "x_m": errors.x,
        "y_m": errors.y,
        "z_m": errors.z,
    }
    stats = {k: float(v.double().mean()) for k, v in out.items()}
    stats["mean_rotation_deg"] = (stats["roll_deg"] + stats["pitch_deg"] + stats["yaw_deg"]) / 3
    stats["mean_translation_m"] = (stats["x_m"] + stats["y_m"] + stats["z_m"]) / 3
    angle, trans = errors.angle.double(), errors.translation.double()
    stats.update(
        angle_mean_deg=float(angle.mean()),
        angle_median_deg=float(angle.median()),
        translation_mean_m=float(trans.mean()),
        translation_median_m=float(trans.median()),
    )
    for deg, metres in SUCCESS_THRESHOLDS:
        ok = (angle <= deg) & (trans <= metres)
        stats[f"success_{deg:g}deg_{100 * metres:g}cm"] = float(ok.double().mean())
    stats["samples"] = float(len(angle))
    return stats


def concat_errors(parts: list[PoseErrors]) -> PoseErrors:
    """Concatenate the per-sample fields of several :class:`PoseErrors`."""
    return PoseErrors(*(torch.cat([getattr(p, f) for p in parts]) for f in PoseErrors._fields))


def rate_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a rate measured as ``successes`` of ``trials`` (e.g. the success rate of 8 runs).

    A protocol of 8 seeded starts measures a rate to about +-30 points: 7 of 8 and 5 of 8 are not told apart. The
    Wilson interval stays inside ``[0, 1]`` and is not empty at 0 or ``trials`` successes, where the normal
    approximation collapses. Computed by :meth:`scipy.stats.binomtest`'s ``proportion_ci(method="wilson")``.

    Args:
        successes: how many of the trials succeeded, ``0 <= successes <= trials``.
        trials: how many there were (``> 0``).
        confidence: the interval's coverage, in ``(0, 1)``.

    Returns:
        ``(low, high)`` as fractions.

    Example:
        >>> [round(x, 2) for x in rate_interval(7, 8)]
        [0.53, 0.98]
        >>> [round(x, 2) for x in rate_interval(8, 8)]
        [0.68, 1.0]
    """
    if trials <= 0:
        raise ValueError(f"trials must be > 0, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must lie in [0, trials={trials}], got {successes}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    from scipy.stats import binomtest  # here: importing scipy.stats takes about 0.8 s, which every command paid

    interval = binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return float(interval.low), float(interval.high)
