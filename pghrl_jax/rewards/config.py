"""Constants of every reward component, shared by all variants so that comparisons are fair."""

from __future__ import annotations

import dataclasses

#: Per-term scale (multiplies the raw term in every variant that uses the term). The task term is
#: the largest so that lifting always pays more than holding the cube on the table (the grasp
#: terms together give at most about 2.1 per step).
DEFAULT_TERM_SCALES: tuple[tuple[str, float], ...] = (
    ("p_target", 1.0),
    ("p_finger_close", 0.5),
    ("p_finger_contact", 0.5),
    ("r_dist", 1.0),
    ("r_dist_rest", 1.0),  # = r_dist's: r_dist + r_dist_rest is r_dist's full credit
    ("r_graspable", 1.0),
    ("r_vew", 1.0),
    ("r_task", 5.0),
)


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Every constant of the reward terms and gates; see ``terms.py`` for the formulas.

    Distances in m. ``term_scales`` applies to all variants alike; a variant's own term weights
    express structure (which terms, soft credit), not magnitudes.
    """

    d_grasp: float = 0.05  # eq. 5: lambda = dist < d_grasp (pre-grasp distance)
    d_far: float = 0.5  # p_target saturates at -1 from here (about the arm's reach)
    dist_temperature: float = 0.1  # eq. 4: exp(0.1 / dist)
    dist_floor: float = 1e-4  # dist is floored here inside 0.1 / dist (no division by zero)
    graspable_bonus: float = 0.1  # eq. 1
    q_vew_ref: float = 10.0  # r_vew = Q / (Q + Q_ref): 0.5 at a 2-against-1 cube grasp (Q ~ 10)
    task_needs_lift: bool = True  # r_task pays only while the object is lifted (all variants)
    soft_width: float = 0.02  # m, lambda_soft falls from 1 at d_grasp to 0 at d_grasp + this
    # nu_squeeze (pghrl_squeeze): at least this share of the contact force must cancel out (1 for
    # opposed fingers, 0 for a hand pushing one way). Measured on the MICO scene (tests): open
    # hand pressing the cube onto the table 0.2-0.46, the held cube above 0.9.
    squeeze_min: float = 0.7
    # Discount of potential-based shaping (variants with potential_terms); TD3's gamma.
    shaping_gamma: float = 0.99
    term_scales: tuple[tuple[str, float], ...] = DEFAULT_TERM_SCALES

    def __post_init__(self):
        if self.d_grasp <= 0 or self.d_far <= self.d_grasp:
            raise ValueError(f"need 0 < d_grasp < d_far, got {self.d_grasp}, {self.d_far}")
        if self.q_vew_ref <= 0 or self.soft_width <= 0 or self.dist_floor <= 0:
            raise ValueError("q_vew_ref, soft_width and dist_floor must be positive")
        scales = dict(self.term_scales)
        if scales.get("r_dist_rest", scales.get("r_dist")) != scales.get("r_dist"):
            raise ValueError(
                "term_scales: r_dist_rest must have r_dist's scale (together they pay r_dist's "
                f"full credit); got {scales.get('r_dist_rest')} and {scales.get('r_dist')}"
            )
        if not 0.0 <= self.squeeze_min <= 1.0:
            raise ValueError(
                f"squeeze_min is a share of the contact force, in [0, 1]; got {self.squeeze_min}"
            )

    def scale(self, term: str) -> float:
        scales = dict(self.term_scales)
        if term not in scales:
            raise ValueError(f"no scale for reward term {term!r}; have {sorted(scales)}")
        return scales[term]
