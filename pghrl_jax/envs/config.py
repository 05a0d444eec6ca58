"""Typed configuration of the MICO grasping envs (one frozen dataclass, validated on creation)."""

from __future__ import annotations

import dataclasses
import math

from pghrl_jax.grasp_quality import DEFAULT_RANK_RTOL

TASKS = ("lift", "relocate", "align")

# Episode lengths in control steps (0.05 s each). Lift: 5 s is enough to approach (~1 s),
# close (~0.8 s), lift and still be held for the strict criterion's last 1 s. Relocation and
# alignment add carrying / turning time.
DEFAULT_EPISODE_LENGTH = {"lift": 100, "relocate": 150, "align": 150}

# Start pose: grasp point about 0.15 m above the middle of the cube region, hand pointing down
# (found by IK on the model; tests check the grasp point lands there).
READY_ARM_POSE = (4.5557, 4.0176, 1.9598, 5.928, 1.2759, 1.3233)

# Per-episode physics scales (EnvConfig fields, each a (lo, hi) range) and their allowed span:
# beyond 0.1x-10x a scale is a typo, not a robustness test.
PHYSICS_SCALE_RANGES = (
    "friction_scale_range",
    "mass_scale_range",
    "actuator_gain_scale_range",
    "joint_damping_scale_range",
)
MIN_PHYSICS_SCALE, MAX_PHYSICS_SCALE = 0.1, 10.0


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """All knobs of one MICO grasping env. Lengths in m, angles in rad, times in s."""

    task: str = "lift"
    episode_length: int | None = None  # None: DEFAULT_EPISODE_LENGTH[task]
    ctrl_dt: float = 0.05  # paper Table I "sample time"
    sim_dt: float = 0.01  # physics step: 5 substeps per control step (as Playground's LEAP hand);
    # the scripted grasp holds the cube equally well at 0.005 and 0.01 (tests/test_env.py)
    # Cube: side re-sampled every episode in cube_side * (1 + U(rel_range)) unless fixed.
    cube_side: float = 0.065
    cube_side_rel_range: tuple[float, float] = (-0.05, 0.05)
    fixed_cube_side: float | None = None  # evaluation at one size (e.g. 0.065 * 0.95)
    # Evaluation at several sizes with one compiled env: each episode draws one of these sides
    # uniformly (metrics["cube_side"] tells which). Overrides the range; ignored if fixed.
    cube_side_choices: tuple[float, ...] | None = None
    cube_mass: float = 0.1  # at cube_side; density kept constant across sizes
    # Cube spawn region (world xy, centre +- half extent), yaw uniform in [0, 2 pi).
    cube_region_center: tuple[float, float] = (0.0, -0.40)
    cube_region_half: tuple[float, float] = (0.06, 0.06)
    # Arm start pose: READY_ARM_POSE + U(-arm_start_noise, arm_start_noise) per joint.
    arm_start_noise: float = 0.08
    finger_start: float = 0.2  # Kinova's "open"
    # Task targets.
    lift_height: float = 0.05  # target height of the cube's bottom above the table (paper)
    relocate_radius: tuple[float, float] = (0.12, 0.20)  # target xy offset from start
    relocate_height: tuple[float, float] = (0.05, 0.12)  # target bottom height above table
    align_delta_deg: tuple[float, float] = (90.0, 180.0)  # |target yaw - start yaw|
    # Control: per step, joint targets move by at most speed limit * ctrl_dt and lead the
    # measured angle by at most these bands (no wind-up; fingers may lead to squeeze).
    arm_speed: tuple[float, ...] = (0.628, 0.628, 0.628, 0.838, 0.838, 0.838)
    finger_speed: float = 1.0
    arm_max_lead: float = 0.15
    finger_max_lead: float = 0.45
    # rank(G) tolerance relative to sigma_max (grasp_quality.md: N(G) and Q_vew's rank test).
    grasp_rank_rtol: float = DEFAULT_RANK_RTOL
    # MJX's solver sees at most this many contacts a substep, the deepest (None: every one of
    # the scene's slots). The physics is the scene's while no more touch at once (envs.contact_cap).
    max_contacts: int | None = None
    # Robustness: a state with non-finite numbers or |qvel| above this is reset.
    max_abs_qvel: float = 200.0
    # Physics randomisation: each episode draws one scale per range, U(lo, hi); (1, 1) = off.
    # Sliding friction of the hand-cube contact pairs (the scene's <pair> friction, 1.5).
    friction_scale_range: tuple[float, float] = (1.0, 1.0)
    # Cube density: mass and inertia together, on top of the size's constant-density mass.
    mass_scale_range: tuple[float, float] = (1.0, 1.0)
    # Position servos' stiffness kp (gain and bias together, so each stays a servo).
    actuator_gain_scale_range: tuple[float, float] = (1.0, 1.0)
    # Passive damping of the arm and finger joints.
    joint_damping_scale_range: tuple[float, float] = (1.0, 1.0)
    # Evaluation at one physics setting: override the friction / mass ranges.
    fixed_friction_scale: float | None = None
    fixed_mass_scale: float | None = None
    # Evaluation at several physics settings with one compiled env: (friction, mass) scales that
    # numbered episodes take in turn (episode k: k mod their number; equal counts each), drawn
    # uniformly by unnumbered ones. Overrides the friction / mass ranges (the others still apply).
    physics_conditions: tuple[tuple[float, float], ...] | None = None
    # Gaussian noise (std, observation units) on the observation the policy sees; not on metrics.
    obs_noise_std: float = 0.0
    # Curriculum over the randomisation above (0: off, every episode draws from the full ranges).
    # N > 0: each training env starts at the scene's physics without noise, and each episode it
    # ends in success moves its ranges and noise 1/N of the way from nominal to the full ones.
    # Episodes started by reset (evaluation) run at the curriculum's start.
    physics_curriculum_successes: int = 0
    # Success thresholds (tasks.md).
    lift_success_error: float = 0.05
    lift_strict_error: float = 0.01
    relocate_success_error: float = 0.10
    relocate_strict_error: float = 0.02
    align_success_deg: float = 10.0
    align_strict_deg: float = 5.0
    strict_hold_time: float = 1.0

    def __post_init__(self):
        if self.task not in TASKS:
            raise ValueError(f"EnvConfig.task: unknown task {self.task!r}; choose one of {TASKS}")
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"EnvConfig.episode_length must be >= 1, got {self.episode_length}")
        for name in ("ctrl_dt", "sim_dt", "cube_side", "cube_mass", "finger_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"EnvConfig.{name} must be > 0, got {getattr(self, name)}")
        ratio = self.ctrl_dt / self.sim_dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                f"EnvConfig.ctrl_dt ({self.ctrl_dt}) must be a multiple of sim_dt ({self.sim_dt})"
            )
        lo, hi = self.cube_side_rel_range
        if not (-0.5 < lo <= hi < 0.5):
            raise ValueError(
                f"EnvConfig.cube_side_rel_range must satisfy -0.5 < lo <= hi < 0.5, got {(lo, hi)}"
            )
        if self.fixed_cube_side is not None and not (0.02 <= self.fixed_cube_side <= 0.09):
            raise ValueError(
                f"EnvConfig.fixed_cube_side must be in [0.02, 0.09] m (the hand's span), "
                f"got {self.fixed_cube_side}"
            )
        if self.cube_side_choices is not None:
            sides = self.cube_side_choices
            if len(sides) == 0 or not all(0.02 <= c <= 0.09 for c in sides):
                raise ValueError(
                    f"EnvConfig.cube_side_choices must be a non-empty tuple of sides in "
                    f"[0.02, 0.09] m, got {self.cube_side_choices}"
                )
        if len(self.arm_speed) != 6:
            raise ValueError(f"EnvConfig.arm_speed needs 6 values, got {len(self.arm_speed)}")
        if any(h < 0 for h in self.cube_region_half):
            raise ValueError(
                f"EnvConfig.cube_region_half must be >= 0, got {self.cube_region_half}"
            )
        if self.arm_start_noise < 0:
            raise ValueError(f"EnvConfig.arm_start_noise must be >= 0, got {self.arm_start_noise}")
        cap = self.max_contacts
        if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int) or cap < 1):
            raise ValueError(f"EnvConfig.max_contacts must be None or an int >= 1, got {cap!r}")
        self._check_physics_randomisation()

    def _check_physics_randomisation(self):
        """Scale ranges within [MIN, MAX]_PHYSICS_SCALE, fixed scales too, noise std >= 0."""
        for name in PHYSICS_SCALE_RANGES:
            value = getattr(self, name)
            ok = (
                isinstance(value, (tuple, list))
                and len(value) == 2
                and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)
            )
            if not (ok and MIN_PHYSICS_SCALE <= value[0] <= value[1] <= MAX_PHYSICS_SCALE):
                raise ValueError(
                    f"EnvConfig.{name} must be (lo, hi) with {MIN_PHYSICS_SCALE} <= lo <= hi <= "
                    f"{MAX_PHYSICS_SCALE}, got {value}"
                )
        for name in ("fixed_friction_scale", "fixed_mass_scale"):
            value = getattr(self, name)
            if value is None:
                continue
            if not _is_scale(value):
                raise ValueError(
                    f"EnvConfig.{name} must be None or in [{MIN_PHYSICS_SCALE}, "
                    f"{MAX_PHYSICS_SCALE}], got {value}"
                )
        self._check_physics_conditions()
        std = self.obs_noise_std
        if not (isinstance(std, (int, float)) and math.isfinite(std) and std >= 0):
            raise ValueError(f"EnvConfig.obs_noise_std must be finite and >= 0, got {std}")
        n = self.physics_curriculum_successes
        if not (isinstance(n, int) and not isinstance(n, bool) and n >= 0):
            raise ValueError(f"EnvConfig.physics_curriculum_successes must be an int >= 0, got {n}")
        if n and not (self.randomises_physics or std > 0):
            raise ValueError(
                "EnvConfig.physics_curriculum_successes is set, but nothing is randomised: set a "
                "*_scale_range or obs_noise_std"
            )

    def _check_physics_conditions(self):
        """Pairs of scales in the allowed span; alone in deciding friction, mass and the episode
        number's meaning (cube_side_choices also reads it)."""
        conditions = self.physics_conditions
        if conditions is None:
            return
        ok = isinstance(conditions, tuple) and len(conditions) > 0
        ok = ok and all(
            isinstance(c, tuple) and len(c) == 2 and all(_is_scale(v) for v in c)
            for c in conditions
        )
        if not ok:
            raise ValueError(
                "EnvConfig.physics_conditions must be a non-empty tuple of (friction, mass) scale "
                f"pairs, each in [{MIN_PHYSICS_SCALE}, {MAX_PHYSICS_SCALE}], got {conditions}"
            )
        clash = [
            n
            for n in ("fixed_friction_scale", "fixed_mass_scale", "cube_side_choices")
            if getattr(self, n) is not None
        ] + [
            n
            for n in ("friction_scale_range", "mass_scale_range")
            if tuple(getattr(self, n)) != (1.0, 1.0)
        ]
        if clash:
            raise ValueError(
                f"EnvConfig.physics_conditions sets friction and mass per numbered episode: "
                f"leave {clash} at their defaults (fix the cube's size with fixed_cube_side)"
            )

    @property
    def scales_physics(self) -> bool:
        """Whether an episode may run other than the scene's friction, cube density, servo kp or
        joint damping (else the env steps the scene's model fields untouched)."""
        ranged = any(tuple(getattr(self, n)) != (1.0, 1.0) for n in PHYSICS_SCALE_RANGES)
        fixed = (self.fixed_friction_scale, self.fixed_mass_scale, self.physics_conditions)
        return ranged or any(v is not None for v in fixed)

    @property
    def randomises_physics(self) -> bool:
        """Whether some scale is drawn per episode (a range, not a fixed value)."""
        return any(
            tuple(getattr(self, n)) != (1.0, 1.0)
            and not (n == "friction_scale_range" and self.fixed_friction_scale is not None)
            and not (n == "mass_scale_range" and self.fixed_mass_scale is not None)
            for n in PHYSICS_SCALE_RANGES
        )

    @property
    def curriculum(self) -> bool:
        return self.physics_curriculum_successes > 0

    @property
    def n_substeps(self) -> int:
        return int(round(self.ctrl_dt / self.sim_dt))

    @property
    def horizon(self) -> int:
        return self.episode_length or DEFAULT_EPISODE_LENGTH[self.task]

    @property
    def strict_hold_steps(self) -> int:
        return int(math.ceil(self.strict_hold_time / self.ctrl_dt))


def _is_scale(value) -> bool:
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    return number and MIN_PHYSICS_SCALE <= value <= MAX_PHYSICS_SCALE
