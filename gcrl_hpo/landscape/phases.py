"""Phase boundaries t_ls(i): the paper's table, the evaluation step grid, and the calibration rule.

A landscape trains its design in P phases; phase i ends at step t_ls(i). The end steps come from the spec
(``[phases] steps = [...]``; :data:`PAPER_PHASE_STEPS` is the paper's table) or are calibrated from a reference run of
the agent's default configuration (paper, appendix "Phase Splitting" and "Phase selection"):

1. evaluate the reference at the step grid :func:`paper_eval_steps` (the paper's 21 steps over 10^6 steps);
2. interpolate the success curve S(t) linearly between the evaluation steps;
3. the target is τ = 0.95 · S(t_final), 95 % of the final success;
4. 100 % progress T is the **last** step at which the curve reaches τ from below: the start of the final stretch of
   the curve that stays ≥ τ (:func:`progress_step`);
5. phase i of P ends at t_ls(i) = ⌊i · T / P⌋ (:func:`split_phases`).

Everything here is a pure function of plain numbers, so the rule is tested on hand-made curves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from gcrl_hpo.errors import GcrlHpoError

__all__ = [
    "halving_size",
    "PAPER_DATASETS",
    "PAPER_EVAL_STEPS_THOUSANDS",
    "PAPER_MAX_STEPS",
    "PAPER_PHASE_COUNT",
    "PAPER_PHASE_STEPS",
    "PAPER_THRESHOLD",
    "CalibrationError",
    "PhaseError",
    "calibrated_phase_steps",
    "paper_eval_steps",
    "paper_phase_steps",
    "progress_step",
    "split_phases",
]

#: The reference run's budget in the paper: 10^6 training steps.
PAPER_MAX_STEPS = 1_000_000
#: τ / S(t_final): the target is 95 % of the final success.
PAPER_THRESHOLD = 0.95
#: P, the number of phases.
PAPER_PHASE_COUNT = 4
#: The paper's evaluation steps divided by 1000 (denser early, where the curve changes most), over 10^6 steps.
PAPER_EVAL_STEPS_THOUSANDS: tuple[float, ...] = (
    1, 2.5, 5, 7.5, 10, 20, 30, 40, 50, 75, 100, 150, 200, 300, 400, 500, 600, 700, 800, 900, 1000,
)  # fmt: skip

#: The paper's environments and the OGBench dataset each one stands for. The paper names the cube environment only
#: "cube"; we take ``cube-single-play-v0``, OGBench's single-cube play dataset (the paper uses play/navigate datasets
#: and OGBench's default AWR temperatures). That choice is ours; the paper does not state it.
PAPER_DATASETS: dict[str, str] = {
    "antmaze-medium": "antmaze-medium-navigate-v0",
    "antmaze-large": "antmaze-large-navigate-v0",
    "cube": "cube-single-play-v0",
    "scene": "scene-play-v0",
}

_PAPER_TABLE: dict[str, dict[str, tuple[int, int, int, int]]] = {
    "crl": {
        "antmaze-medium": (39772, 79545, 119318, 159090),
        "antmaze-large": (231625, 463250, 694875, 926500),
        "cube": (78879, 157758, 236637, 315517),
        "scene": (13250, 26500, 39750, 53000),
    },
    "gciql": {
        "antmaze-medium": (205069, 410138, 615208, 820277),
        "antmaze-large": (156574, 313148, 469722, 626296),
        "cube": (237395, 474791, 712187, 949583),
        "scene": (211428, 422857, 634285, 845714),
    },
    "gcivl": {
        "antmaze-medium": (216448, 432896, 649345, 865793),
        "antmaze-large": (10741, 21482, 32223, 42964),
        "cube": (11722, 23444, 35166, 46888),
        "scene": (142250, 284500, 426750, 569000),
    },
    "qrl": {
        "antmaze-medium": (77687, 155375, 233062, 310750),
        "antmaze-large": (100555, 201111, 301666, 402222),
        "cube": (202250, 404500, 606750, 809000),
        "scene": (20937, 41875, 62812, 83750),
    },
}

#: The paper's table "Training steps required to achieve 95 % performance": the end steps t_ls(1..4) of the four
#: phases, keyed by (agent, OGBench dataset name). Every row is ⌊i · T / 4⌋ of a real-valued T in
#: [t_ls(4), t_ls(4) + 1), i.e. the rounding of :func:`split_phases`.
PAPER_PHASE_STEPS: dict[tuple[str, str], tuple[int, ...]] = {
    (agent, PAPER_DATASETS[env]): steps for agent, rows in _PAPER_TABLE.items() for env, steps in rows.items()
}


#: Slack of the floor in :func:`split_phases`, in steps: far below the paper's rounding, far above float noise.
_FLOOR_SLACK = 1e-6


class PhaseError(GcrlHpoError, ValueError):
    """Phase boundaries cannot be determined from what was given (the message says why and what to do)."""


class CalibrationError(PhaseError):
    """The reference learning curve gives no 100 % progress point (e.g. its final success is 0)."""


def paper_phase_steps(agent: str, dataset: str) -> tuple[int, ...]:
    """The paper's end steps t_ls(1..4) for ``agent`` on ``dataset`` (an OGBench dataset name)."""
    try:
        return PAPER_PHASE_STEPS[(agent.lower(), dataset)]
    except KeyError:
        known = ", ".join(f"{a} × {d}" for a, d in sorted(PAPER_PHASE_STEPS))
        raise PhaseError(
            f"the paper's phase table has no entry for agent {agent!r} on dataset {dataset!r}; it covers {known}. "
            "Give the phase end steps ([phases] steps = [...]) or calibrate them ([phases] calibrate = true)."
        ) from None


def paper_eval_steps(max_steps: int = PAPER_MAX_STEPS) -> list[int]:
    """The paper's evaluation step grid scaled from 10^6 steps to ``max_steps``.

    Step k is ``round(g_k · max_steps / 1000)`` for the grid g (in thousands of 10^6 steps), at least 1; steps that
    coincide after rounding (tiny budgets) are kept once. The last step is always ``max_steps``.
    """
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise PhaseError(f"max_steps = {max_steps!r}: must be a positive integer")
    steps = sorted({max(1, round(g * max_steps / 1000)) for g in PAPER_EVAL_STEPS_THOUSANDS})
    return steps


def _check_curve(eval_steps: Sequence[int], success: Sequence[float]) -> tuple[list[int], list[float]]:
    steps = list(eval_steps)
    values = [float(s) for s in success]
    if not steps:
        raise PhaseError("the learning curve is empty: give at least one (evaluation step, success) pair")
    if len(steps) != len(values):
        raise PhaseError(f"{len(steps)} evaluation steps but {len(values)} success values: give one value per step")
    for t in steps:
        if isinstance(t, bool) or not isinstance(t, int) or t < 0:
            raise PhaseError(f"evaluation step {t!r}: steps must be non-negative integers")
    for a, b in zip(steps, steps[1:], strict=False):
        if b <= a:
            raise PhaseError(f"evaluation steps must be strictly increasing, got {a} then {b}")
    for t, s in zip(steps, values, strict=True):
        if not math.isfinite(s):
            raise PhaseError(f"success {s!r} at step {t}: success values must be finite (a diverged run scores 0)")
    return steps, values


def progress_step(eval_steps: Sequence[int], success: Sequence[float], threshold: float = PAPER_THRESHOLD) -> float:
    """100 % training progress T of the piecewise-linear learning curve through ``(eval_steps, success)``.

    With the target τ = ``threshold`` · S(t_n) (S(t_n) the final success), T is the last step at which the curve
    reaches τ from below, i.e. the smallest t such that S(t') ≥ τ for every t' in [t, t_n]:

    * let k be the last evaluation with S(t_k) < τ; the curve crosses τ inside [t_k, t_{k+1}], at
      T = t_k + (τ − S(t_k)) / (S(t_{k+1}) − S(t_k)) · (t_{k+1} − t_k). Dips that come back above τ move T later;
      a value exactly equal to τ counts as reached;
    * if no evaluation is below τ, T = t_0: the curve before the first evaluation is unknown, so the first
      evaluation step is the earliest possible progress point;
    * a decline after a peak does not matter as long as the curve stays ≥ τ.

    Args:
        eval_steps: strictly increasing evaluation steps t_0 < … < t_n.
        success: S(t_k), the success rate at each step (finite).
        threshold: τ / S(t_n), in (0, 1]; the paper's 0.95.

    Returns:
        T as a real number (not rounded), t_0 ≤ T ≤ t_n.

    Raises:
        CalibrationError: the final success is ≤ 0 (a flat zero curve reaches its target everywhere, so it has no
            progress point); PhaseError: malformed input.
    """
    steps, values = _check_curve(eval_steps, success)
    if not 0.0 < threshold <= 1.0:
        raise PhaseError(f"threshold = {threshold!r}: must lie in (0, 1]")
    final = values[-1]
    if final <= 0.0:
        raise CalibrationError(
            f"the reference run's final success is {final:g} at step {steps[-1]}: a curve that ends at 0 reaches "
            f"{threshold:g} × 0 everywhere, so it has no 100 % progress point. Give the phase end steps explicitly "
            "([phases] steps = [...]) or calibrate with an agent configuration that learns on this dataset."
        )
    target = threshold * final
    below = [k for k, s in enumerate(values) if s < target]
    if not below:
        return float(steps[0])
    k = below[-1]  # k < n because S(t_n) = final ≥ τ
    s0, s1 = values[k], values[k + 1]
    return steps[k] + (target - s0) / (s1 - s0) * (steps[k + 1] - steps[k])


def split_phases(progress: float, count: int) -> list[int]:
    """End steps t_ls(i) = ⌊i · T / P⌋ of P = ``count`` equal phases of T = ``progress`` steps.

    The floor reproduces every row of the paper's table (:data:`PAPER_PHASE_STEPS`) from a real-valued T. A value
    within 10^-6 steps below an integer counts as that integer, so float noise of the interpolation (3499.9999999999995
    for 3500) does not lose a step. The result is strictly increasing, positive, and ends at ⌊T⌋; that needs T ≥ P
    (each phase at least one step).
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise PhaseError(f"phase count = {count!r}: must be a positive integer")
    if not math.isfinite(progress) or progress < count:
        raise PhaseError(
            f"100 % progress T = {progress!r} steps is too short to split into {count} phases of at least one step "
            f"each (needs T ≥ {count}); evaluate the reference run later or use fewer phases"
        )
    return [math.floor(i * progress / count + _FLOOR_SLACK) for i in range(1, count + 1)]


def calibrated_phase_steps(
    eval_steps: Sequence[int],
    success: Sequence[float],
    count: int = PAPER_PHASE_COUNT,
    threshold: float = PAPER_THRESHOLD,
) -> list[int]:
    """The paper's calibration rule: P = ``count`` end steps from a reference learning curve.

    ``split_phases(progress_step(eval_steps, success, threshold), count)``; see those two functions for the edge
    cases (dips, a curve above target from the first evaluation, a flat zero curve → :class:`CalibrationError`).
    """
    return split_phases(progress_step(eval_steps, success, threshold), count)


def halving_size(trials: int, reduction: int, phase: int) -> int:
    """Successive halving's configurations in phase ``phase`` (1-based): n_1 = ``trials``,
    n_(i+1) = ⌈n_i / reduction⌉."""
    size = trials
    for _ in range(phase - 1):
        size = -(-size // reduction)
    return size
