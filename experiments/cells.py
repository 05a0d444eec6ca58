"""What a sweep call does with each (task, variant) cell, decided from the results folder before
anything is built or compiled: ``CellPlan`` and ``plan_cell`` (skip, resume, train, fine-tune),
the env step a cell resumes from, and where relocate/align start: the lift cell of the folder
(``lift_start``, ``usable_lift_cell``) or, with --start-from, a cloned policy (``cloned_start``).
``--check-only`` prints these plans; the training acts on them."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from experiments.common import CELL, POLICY_FILE
from experiments.config import SweepConfig


@dataclasses.dataclass(frozen=True)
class CellPlan:
    """What a call does with one cell, decided from the folder before anything is built:
    the training acts on it, ``--check-only`` prints it (a GPU command's refusals show on the CPU
    machine first, not after a machine start)."""

    task: str
    variant: str
    skip: bool = False  # finished earlier
    previous: dict | None = None  # done.json of a cell the time cap stopped (kept until replaced)
    resuming: bool = False  # a finished checkpoint of this cell exists
    lift_done: dict | None = None  # relocate/align: the lift cell's done.json
    init_from: str | None = None  # relocate/align: the lift checkpoint or policy file
    start_kind: str | None = None  # "checkpoint" or "policy file"

    def describe(self, config: SweepConfig) -> str:
        name = f"[{self.task}/{self.variant}]"
        if self.skip:
            return f"{name} finished earlier: skipped"
        lines = []
        if self.previous is not None:
            then = (
                "resuming"
                if self.resuming
                else "Brax cells keep no checkpoints: it trains again from the start"
                if config.learner != "td3"
                else "its checkpoints are gone, so it trains again from the start"
            )
            lines.append(
                f"{name} was stopped at {self.previous['env_steps']:,} env steps by the time cap: {then}"
            )
        if self.lift_done is not None and self.lift_done.get("capped") and self.previous is None:
            lines.append(
                f"{name} note: lift/{self.variant} was stopped by the time cap at "
                f"{self.lift_done['env_steps']:,} of {self.lift_done['budget_env_steps']:,} env steps; "
                "fine-tuning from there"
            )
        fresh = not self.resuming
        lines.append(
            f"{name} {'resuming' if self.resuming else 'training'}: {config.budget(self.task):,} env steps per seed"
            + (f", starting from {self.init_from}" if self.init_from and fresh else "")
            + (
                f" (actors only: fresh critics learn alone for {config.td3().critic_warmup_env_steps:,} env steps)"
                if self.start_kind == "policy file" and fresh
                else ""
            )
        )
        return "\n".join(lines)


def plan_cell(config: SweepConfig, task: str, variant: str, out: Path) -> CellPlan:
    """The cell's plan; RuntimeError when a relocate/align cell has no usable lift cell to start from."""
    from pghrl_jax.td3.checkpoint import has_checkpoint

    cell = out / task / variant
    previous = None
    if (cell / "done.json").exists():
        previous = json.loads((cell / "done.json").read_text())
        if not previous.get("capped"):
            return CellPlan(task, variant, skip=True)
    lift_done, init_from, start_kind = None, None, None
    if task != "lift" and config.start_from:
        try:
            init_from, start_kind = cloned_start(config, task), "policy file"
        except ValueError as exc:
            raise RuntimeError(
                f"{task}/{variant} starts from --start-from {config.start_from}, but {exc}"
            ) from None
    elif task != "lift":
        try:
            lift_done, (init_from, start_kind) = usable_lift_cell(config, out, variant)
        except ValueError as exc:
            raise RuntimeError(f"{task}/{variant} fine-tunes the lift policy, but {exc}") from None
    # Only a finished checkpoint resumes: a call killed before its first one left config files
    # there, and this call starts over from the lift policy (train ignores init_from on resume).
    return CellPlan(
        task,
        variant,
        previous=previous,
        resuming=has_checkpoint(str(cell / "checkpoints")),
        lift_done=lift_done,
        init_from=init_from,
        start_kind=start_kind,
    )


def resume_step(config: SweepConfig, plan: CellPlan, out: Path) -> int:
    """The env step a cell continues from (0: fresh): cells train together only from one step."""
    from pghrl_jax.td3.checkpoint import latest_checkpoint_step

    return (
        latest_checkpoint_step(str(out / plan.task / plan.variant / "checkpoints"))
        if plan.resuming
        else 0
    )


def lift_start(out: Path, variant: str) -> tuple[str, str] | None:
    """Where relocate/align start: the lift cell's checkpoint (actors, critics, targets) when it
    is on this machine, else its policy file (actors and normalisers; fresh critics warm up
    first): checkpoints are too big to bring back from a GPU machine, policy files are
    committed with the results. None when the cell has neither."""
    from pghrl_jax.td3.checkpoint import has_checkpoint

    lift = out / "lift" / variant
    ckpt_dir = lift / "checkpoints"
    if has_checkpoint(str(ckpt_dir)):
        return str(ckpt_dir), "checkpoint"
    if (lift / POLICY_FILE).exists():
        return str(lift / POLICY_FILE), "policy file"
    return None


def usable_lift_cell(config: SweepConfig, out: Path, variant: str) -> tuple[dict, tuple[str, str]]:
    """lift/<variant>'s done.json and where relocate/align start from it (``lift_start``);
    ValueError saying why it cannot be fine-tuned: unfinished, trained with other seed numbers
    (seed k fine-tunes lift seed k; a one-seed lift cell starts every seed), on another MJCF scene
    (its policy would see observations it never saw), or with neither a checkpoint nor a policy file."""
    from pghrl_jax.envs.scene import scene_fingerprint

    done_path = out / "lift" / variant / "done.json"
    if not done_path.exists():
        raise ValueError(f"lift/{variant} in {out} is not finished (no done.json)")
    done = json.loads(done_path.read_text())
    seeds = list(range(config.first_seed, config.first_seed + config.seeds))
    if "seeds" in done and len(done["seeds"]) > 1 and list(done["seeds"]) != seeds:
        raise ValueError(
            f"lift/{variant} in {out} was trained with seeds {done['seeds']}, this call trains "
            f"seeds {seeds} (--seeds, --first-seed): seed k fine-tunes lift seed k (a one-seed "
            "lift cell would start every seed)"
        )
    if done.get("scene_sha256") != scene_fingerprint():
        raise ValueError(
            f"lift/{variant} in {out} was trained on another MJCF scene than mjcf/ now holds "
            "(done.json scene_sha256); retrain lift on this scene first"
        )
    if done.get("learner", "td3") != "td3":
        raise ValueError(
            f"lift/{variant} in {out} was trained by {done['learner']}: fine-tuning starts from "
            "TD3 lift cells only for now"
        )
    start = lift_start(out, variant)
    if start is None:
        raise ValueError(
            f"lift/{variant} in {out} has neither a checkpoint nor a policy file to fine-tune from"
        )
    return done, start


#: TD3Config fields a cloned actor was fitted under that must hold for the fine-tuning too: the
#: network (else the file does not load) and what the actor's inputs are (else it loads, and sees
#: inputs it was not fitted on).
CLONE_FIELDS = ("actor_hidden_sizes", "layer_norm", "normalize_observations", "normalizer_clip")


def cloned_start(config: SweepConfig, task: str) -> str:
    """The policy file relocate/align start from with --start-from; ValueError saying why it cannot:
    missing, cloned for another scene or episode length (it would see observations it never saw:
    the observation holds the episode's elapsed fraction), under another actor or normaliser, or
    with another number of seeds than this call trains (one cloned seed would start every seed;
    seed k of this call starts from the k-th cloned seed)."""
    from pghrl_jax.envs.scene import scene_fingerprint

    folder = Path(config.start_from) / task / CELL
    policy, record = folder / POLICY_FILE, folder / "bc.json"
    if not policy.exists() or not record.exists():
        raise ValueError(
            f"{folder} holds no {POLICY_FILE} and bc.json (make them with "
            f"`python -m experiments.imitate --task {task} --out {config.start_from}`)"
        )
    try:
        bc = json.loads(record.read_text())
        scene, seeds, cloned_td3 = bc["scene_sha256"], bc["config"]["seeds"], bc["td3_config"]
        length = bc["episode_length"]
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{record} is not a record of experiments.imitate ({exc!r})") from None
    if scene != scene_fingerprint():
        raise ValueError(
            f"{record} was cloned on another MJCF scene than mjcf/ now holds (scene_sha256)"
        )
    if length != config.env_config(task).horizon:
        raise ValueError(
            f"{policy} was cloned on episodes of {length} steps, this call's {task} episodes have "
            f"{config.env_config(task).horizon}"
        )
    if seeds not in (1, config.seeds):
        raise ValueError(f"{policy} holds {seeds} seeds, this call trains {config.seeds}")
    ours = config.td3().to_dict()
    differ = [f for f in CLONE_FIELDS if cloned_td3.get(f) != ours[f]]
    if differ:
        raise ValueError(
            f"{policy} was cloned under another actor or normaliser: "
            + ", ".join(f"{f} {cloned_td3.get(f)!r} (now {ours[f]!r})" for f in differ)
        )
    return str(policy)


def lift_cell_problems(config: SweepConfig, out: Path) -> list[str]:
    """relocate/align without lift in this call start from lift cells already in the folder (or,
    with --start-from, from cloned policies): what is wrong with them, before anything is compiled."""
    if config.start_from:
        problems = []
        for task in [t for t in ("relocate", "align") if t in config.tasks]:
            try:
                cloned_start(config, task)
            except ValueError as exc:
                problems.append(str(exc))
        return problems
    if "lift" in config.tasks or not {"relocate", "align"} & set(config.tasks):
        return []
    problems = []
    for variant in config.variants:
        try:
            usable_lift_cell(config, out, variant)
        except ValueError as exc:
            problems.append(str(exc))
    return problems


def cells_in_training_order(config: SweepConfig) -> list[tuple[str, str]]:
    """(task, variant) in the order a call trains them: lift first (relocate/align fine-tune it)."""
    return [
        (t, v) for t in ("lift", "relocate", "align") if t in config.tasks for v in config.variants
    ]
