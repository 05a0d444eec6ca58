"""Behaviour cloning of the scripted expert: how much of its success does a TD3-shaped actor keep?

The scripted expert (`pghrl_jax.envs.scripted`) relocates and aligns far more often than any
learned policy (docs/results.md). This clones it: the expert's episodes are recorded (observations
and actions, as the policy would see and send them), the sweep's actor (`--td3-preset`, the GPU
sweep's `parallel` by default: same network, same normaliser) is fitted to them by regression
(`pghrl_jax.td3.imitation`), one per seed, and evaluated exactly as the sweep's final
evaluation (same episodes, same success rules). The result is also a policy file in the sweep's
format, a start for TD3 fine-tuning.

    python -m experiments.imitate --task relocate --demos 256 --out runs/imitate

With `--dagger-rounds N` (DAgger, Ross et al. 2011) the clones then drive N rounds of
`--dagger-episodes` new episodes (episode i by seed i mod seeds), the expert labels every state
they reach with its own action, and the actors are refitted from scratch on all labels so far:
the clones learn to correct the drift that plain cloning never shows them.

Writes OUT/TASK/demos.npz (the recorded episodes; reused when a later call asks for the same
task, count, seed, scene and episode length), OUT/TASK/dagger_<k>.npz per DAgger round (reused
likewise: a crashed run resumes at its first missing round) and, laid out as a sweep cell (so that
`python -m experiments.compare OUT/TASK/cloned <sweep folder>/TASK/<variant>` tests them),
OUT/TASK/cloned/: policy.msgpack, eval.json (per seed and size, per-episode outcomes, as the
sweep's) and, last, bc.json (config, scene, losses, success per seed, the expert's success on
its demonstrations, timings); prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from experiments import validate, watchdog
from experiments.common import (
    CELL,
    FINAL_EVAL_RNG,
    POLICY_FILE,
    eval_entry,
    from_json_values,
    print_table,
)
from experiments.config import TRAINING_SIDE
from pghrl_jax.files import atomic_file

DEFAULT_OUT = Path("runs/imitate")
#: Evaluated as the sweep's final evaluation evaluates them (one size: the same episodes); the
#: sweep evaluates lift at several sizes in turn, so lift is not offered.
CLONED_TASKS = ("relocate", "align")


@dataclasses.dataclass(frozen=True)
class ImitateConfig:
    """One behaviour-cloning run; saved in bc.json and printed at the start."""

    task: str = "relocate"
    demos: int = 256  # scripted episodes recorded
    demo_seed: int = 100  # their random starts (the sweep evaluates with another key)
    successful_only: bool = True  # clone only the episodes the expert succeeded in
    seeds: int = 5
    first_seed: int = 0
    td3_preset: str = "parallel"  # the actor's architecture and normaliser settings
    steps: int = (
        5_000  # minibatches of regression (the committed clones: their loss still fell slowly)
    )
    batch_size: int = 1024
    learning_rate: float = 1e-3
    eval_episodes: int = 100
    expert_batch: int = 32  # envs the expert steps at once
    dagger_rounds: int = 0  # DAgger rounds after cloning (0: plain behaviour cloning)
    dagger_episodes: int = 256  # episodes the clones drive per round, labelled by the expert

    def __post_init__(self):
        from pghrl_jax.td3.config import PRESETS

        if self.task not in CLONED_TASKS:
            raise ValueError(
                f"--task: {self.task!r} is not cloned; choose from {list(CLONED_TASKS)} (lift's "
                "learned policies are what relocate/align fine-tune otherwise)"
            )
        validate.choice(self.td3_preset, "--td3-preset", sorted(PRESETS))
        for name in ("demos", "eval_episodes", "dagger_episodes"):
            validate.episodes(getattr(self, name), _flag(name))
        validate.seeds(self.seeds)
        for name in ("demo_seed", "first_seed"):
            validate.seed(getattr(self, name), _flag(name))
        validate.seed(
            self.first_seed + self.seeds - 1, "the last seed (--first-seed + --seeds - 1)"
        )
        validate.count(self.steps, "--steps")
        validate.count(self.batch_size, "--batch-size")
        validate.count(
            self.expert_batch, "--expert-batch", validate.MAX_ENVS
        )  # envs stepped at once
        validate.integer(self.dagger_rounds, "--dagger-rounds", 0, 1000)
        validate.positive(self.learning_rate, "--learning-rate")


def _flag(field: str) -> str:
    return "--" + field.replace("_", "-")


#: ImitateConfig fields that do not change what is recorded (a DAgger round's data depends on
#: every other one: the clones that drove it were fitted with them).
NOT_RECORDED = ("eval_episodes", "expert_batch", "dagger_rounds")


def _recording_meta(config: ImitateConfig, env, fields) -> dict:
    from pghrl_jax.envs.scene import scene_fingerprint
    from pghrl_jax.envs.scripted import EXPERT_SETTINGS

    return {
        **{f: getattr(config, f) for f in fields},
        "scene_sha256": scene_fingerprint(),
        "episode_length": env.episode_length,
        "observation_size": env.observation_size,
        "expert": EXPERT_SETTINGS,
    }


def _saved(path: Path, meta: dict, desc: str) -> dict[str, np.ndarray] | None:
    """The recording at `path` if it was made with `meta`, else None."""
    if path.exists():
        with np.load(path) as f:
            if json.loads(str(f["meta"])) == meta:
                print(f"{desc}: reusing {path}")
                return {k: f[k] for k in f.files if k != "meta"}
    return None


def _record(
    env, path: Path, meta: dict, keys, batch: int, desc: str, policy=None
) -> dict[str, np.ndarray]:
    """`rollout(record=True)` from `keys`, saved at `path` (atomically) with `meta`."""
    from tqdm import tqdm

    from pghrl_jax.envs.scripted import rollout

    with tqdm(total=len(keys), desc=desc, unit="ep") as bar:

        def progress(n):
            bar.update(n)
            watchdog.beat()

        got = rollout(
            env, keys, min(batch, len(keys)), record=True, progress=progress, policy=policy
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as f:
        np.savez_compressed(f, meta=json.dumps(meta), **got)
    return got


def record_demos(config: ImitateConfig, env, path: Path) -> dict[str, np.ndarray]:
    """The expert's recorded episodes, from `path` when it holds the same task, count, seed, scene
    and episode length."""
    import jax

    meta = _recording_meta(config, env, ("task", "demos", "demo_seed"))
    desc = f"scripted {config.task} episodes"
    got = _saved(path, meta, desc)
    if got is None:
        keys = jax.random.split(jax.random.PRNGKey(config.demo_seed), config.demos)
        got = _record(env, path, meta, keys, config.expert_batch, desc)
    return got


def dagger_meta(config: ImitateConfig, env, round_: int) -> dict:
    fields = [f.name for f in dataclasses.fields(ImitateConfig) if f.name not in NOT_RECORDED]
    return {**_recording_meta(config, env, fields), "round": round_}


def driving_seed(episodes: np.ndarray, num_seeds: int) -> np.ndarray:
    """Which seed's clone drives each of the numbered episodes of a DAgger round."""
    return episodes % num_seeds


def clone_driver(td3_config, env, params, normalizer):
    """(obs, episode numbers) -> actions of the seeds' clones (leading seed axis of `params`),
    episode i driven by seed i mod seeds: `rollout`'s `policy`."""
    import jax
    import jax.numpy as jnp

    from pghrl_jax.td3.evaluate import make_policy
    from pghrl_jax.td3.networks import make_networks

    act = jax.jit(
        jax.vmap(
            make_policy(
                make_networks(td3_config, env.observation_size, env.action_size), td3_config
            ),
            in_axes=(0, 0, None),
        )
    )
    num_seeds = jax.tree_util.tree_leaves(params)[0].shape[0]

    def drive(obs, episodes):
        every_seed = np.asarray(act(params, normalizer, jnp.asarray(obs)))  # (seeds, envs, actions)
        return every_seed[driving_seed(episodes, num_seeds), np.arange(len(episodes))]

    return drive


def dagger_round(
    config: ImitateConfig, env, path: Path, round_: int, fitted
) -> dict[str, np.ndarray]:
    """DAgger round `round_` (from 0): `config.dagger_episodes` new episodes the clones drive and
    the expert labels; from `path` when it holds this round of the same run. `fitted()` gives
    (td3_config, params, normaliser) of the clones fitted on the rounds before: called only when
    the round must be recorded."""
    import jax

    meta = dagger_meta(config, env, round_)
    desc = f"DAgger round {round_ + 1}: clones drive"
    got = _saved(path, meta, desc)
    if got is None:
        keys = jax.random.split(
            jax.random.fold_in(jax.random.PRNGKey(config.demo_seed), round_ + 1),
            config.dagger_episodes,
        )  # not the demonstrations' starts
        td3_config, params, normalizer = fitted()
        got = _record(
            env,
            path,
            meta,
            keys,
            config.expert_batch,
            desc,
            policy=clone_driver(td3_config, env, params, normalizer),
        )
    return got


def demonstration_pairs(
    demos: dict[str, np.ndarray], successful_only: bool
) -> tuple[np.ndarray, np.ndarray, int]:
    """(obs, actions) of the steps to clone: live steps of the episodes kept; and how many were kept."""
    keep = ~demos["ik_failed"].astype(bool)
    if successful_only:
        keep &= demos["success"] > 0.5
    if not keep.any():
        raise ValueError(
            "no demonstration episode to clone (the expert failed in every recorded episode)"
        )
    live = demos["alive"][keep] > 0.5
    return demos["obs"][keep][live], demos["actions"][keep][live], int(keep.sum())


def evaluate_policy(config: ImitateConfig, td3_config, params, normalizer) -> dict:
    """The sweep's final evaluation of `params`, per seed the per-episode outcomes. One seed per
    call (each on the same episodes: the same key), with a progress bar: on a 2-core CPU a call
    for all five seeds at once once hung with every thread idle."""
    import jax
    from tqdm import tqdm

    from pghrl_jax import td3
    from pghrl_jax.envs.registry import make_env

    env = make_env(config.task, "task_only", cube_side_choices=(TRAINING_SIDE,))
    evals = {}
    for i in tqdm(range(config.seeds), desc="evaluating seeds", unit="seed"):
        one = jax.tree_util.tree_map(lambda x: x[i : i + 1], (params, normalizer))
        res = jax.device_get(
            td3.evaluate(
                env,
                *one,
                num_episodes=config.eval_episodes,
                rng=jax.random.PRNGKey(FINAL_EVAL_RNG),
                config=td3_config,
            )
        )
        # The sweep's eval.json layout (per seed, per size), so `experiments.compare` tests this
        # cell against the sweep's.
        entry = eval_entry(res, 0, np.ones(config.eval_episodes, bool))
        evals[str(config.first_seed + i)] = {"0%": entry}
    return evals


def fit(config: ImitateConfig, td3_config, env, obs: np.ndarray, actions: np.ndarray, desc: str):
    """`behavior_cloning` of every seed on (obs, actions), with a progress bar."""
    from tqdm import tqdm

    from pghrl_jax.td3.imitation import behavior_cloning

    seeds = list(range(config.first_seed, config.first_seed + config.seeds))
    with tqdm(total=config.steps, desc=desc, unit="step") as bar:

        def progress(done, loss):
            bar.update(done - bar.n)
            watchdog.beat()
            bar.set_postfix(loss=f"{float(np.mean(loss)):.4f}")

        return behavior_cloning(
            td3_config,
            env.observation_size,
            env.action_size,
            obs,
            actions,
            seeds,
            steps=config.steps,
            batch_size=config.batch_size,
            learning_rate=config.learning_rate,
            progress=progress,
        )


def round_record(
    config: ImitateConfig, round_: int, got: dict[str, np.ndarray], steps_added: int
) -> dict:
    """bc.json's row of a DAgger round: how the clones that drove it did on its episodes."""
    ok = ~got["ik_failed"].astype(bool)
    by_seed = driving_seed(np.arange(len(ok)), config.seeds)
    return {
        "round": round_ + 1,
        "episodes": int(ok.sum()),
        "steps_added": steps_added,
        "clone_success_pct": 100 * float(got["success"][ok].mean()),
        "clone_success_pct_per_seed": [
            100 * float(got["success"][ok & (by_seed == i)].mean()) for i in range(config.seeds)
        ],
    }


def run(config: ImitateConfig, out: Path) -> dict:
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.envs.scene import scene_fingerprint
    from pghrl_jax.provenance import code_at_start, code_since, environment_record
    from pghrl_jax.td3.checkpoint import save_policy
    from pghrl_jax.td3.config import td3_preset

    print(
        "pghrl_jax behaviour cloning of the scripted expert:",
        json.dumps(dataclasses.asdict(config)),
    )
    code = code_at_start()  # the code this run loaded; bc.json is written an hour or more later
    folder = out / config.task / CELL
    env = make_env(config.task, "task_only")  # rewards play no part in cloning
    td3_config = td3_preset(config.td3_preset)
    t0 = time.perf_counter()
    demos = record_demos(config, env, out / config.task / "demos.npz")
    demo_seconds = time.perf_counter() - t0
    obs, actions, kept = demonstration_pairs(demos, config.successful_only)
    print(
        f"demonstrations: {kept} of {config.demos} episodes kept ({obs.shape[0]:,} steps); "
        f"the expert succeeded in {100 * demos['success'].mean():.1f} %"
    )
    all_obs, all_actions, rounds = [obs], [actions], []
    seconds = {"demonstrations": demo_seconds, "cloning": 0.0, "dagger_episodes": 0.0}

    def fitted(desc="behaviour cloning"):
        t = time.perf_counter()
        params, normalizer, losses = fit(
            config, td3_config, env, np.concatenate(all_obs), np.concatenate(all_actions), desc
        )
        seconds["cloning"] += time.perf_counter() - t
        return params, normalizer, losses

    for k in range(config.dagger_rounds):
        t = time.perf_counter()
        cloning_before = seconds["cloning"]
        got = dagger_round(
            config,
            env,
            out / config.task / f"dagger_{k}.npz",
            k,
            lambda: (td3_config, *fitted(f"fit for DAgger round {k + 1}")[:2]),
        )
        seconds["dagger_episodes"] += (
            time.perf_counter() - t - (seconds["cloning"] - cloning_before)
        )
        round_obs, round_actions, _ = demonstration_pairs(
            got, successful_only=False
        )  # every labelled state
        all_obs.append(round_obs)
        all_actions.append(round_actions)
        rounds.append(round_record(config, k, got, int(round_obs.shape[0])))
        print(
            f"DAgger round {k + 1}: the clones succeeded in {rounds[-1]['clone_success_pct']:.1f} % of "
            f"{rounds[-1]['episodes']} episodes; {round_obs.shape[0]:,} labelled steps added"
        )
    params, normalizer, losses = fitted(
        "behaviour cloning"
        if not rounds
        else f"fit on demonstrations + {len(rounds)} DAgger round(s)"
    )
    folder.mkdir(parents=True, exist_ok=True)
    for stale in (
        "bc.json",
        "eval.json",
    ):  # bc.json, written last, marks a finished run (the sweep reads it)
        (folder / stale).unlink(missing_ok=True)
    save_policy(str(folder / POLICY_FILE), params, normalizer)  # before the (long) evaluation
    t2 = time.perf_counter()
    with watchdog.phase(f"final evaluation ({config.eval_episodes} episodes per seed)"):
        evals = evaluate_policy(config, td3_config, params, normalizer)
    seconds["evaluation"] = time.perf_counter() - t2
    (folder / "eval.json").write_text(json.dumps(evals))
    rows = []
    for seed, per_size in evals.items():
        e = {k: from_json_values(v) for k, v in per_size["0%"].items()}
        rows.append(
            {
                "seed": int(seed),
                "success_pct": 100 * float(np.nanmean(e["success"])),
                "strict_success_pct": 100 * float(np.nanmean(e["success_strict"])),
                "dropped_pct": 100 * float(np.nanmean(e["dropped"])),
                "success_dropped_pct": 100 * float(np.nanmean(e["success"] * e["dropped"])),
                "median_task_error": float(np.nanmedian(e["task_error"])),
                "invalid": int(e["invalid"].sum()),
                "final_loss": float(losses[int(seed) - config.first_seed, -1]),
            }
        )
    if rounds:
        print_table(rounds, ["round", "episodes", "steps_added", "clone_success_pct"])
    print_table(rows, list(rows[0]))
    record = {
        "config": dataclasses.asdict(config),
        "td3_config": td3_config.to_dict(),
        "scene_sha256": scene_fingerprint(),
        "episode_length": env.episode_length,
        "code": code_since(code),
        "machine": environment_record(),
        "demo_steps": int(obs.shape[0]),
        "demo_episodes_kept": kept,
        "dagger_rounds": rounds,
        "trained_steps": int(sum(len(o) for o in all_obs)),
        "expert_success_pct": 100 * float(demos["success"].mean()),
        "expert_strict_success_pct": 100 * float(demos["success_strict"].mean()),
        "seconds": seconds,
        "loss_per_chunk": losses.tolist(),
        "rows": rows,
        "mean_success_pct": float(np.mean([r["success_pct"] for r in rows])),
    }
    (folder / "bc.json").write_text(json.dumps(record, indent=2))
    print(
        f"mean success over {config.seeds} seeds: {record['mean_success_pct']:.1f} % "
        f"(the expert: {record['expert_success_pct']:.1f} % on its demonstrations); wrote {folder}"
    )
    return record


#: What a finished (or partly written) run leaves in OUT/TASK/cloned/: refused unless --force.
CLONED_FILES = (POLICY_FILE, "eval.json", "bc.json")


def parse(argv) -> tuple[ImitateConfig, Path, float | None, bool]:
    """The config, --out, --stall-timeout and --force, every one checked (BadInput), and the
    files a run would read or replace, before anything is recorded."""
    defaults = ImitateConfig()
    p = validate.Parser(
        prog=validate.prog("experiments.imitate"), description=__doc__.split("\n\n")[0]
    )
    for f in dataclasses.fields(ImitateConfig):
        flag = _flag(f.name)
        if f.type in ("bool", bool):
            p.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=getattr(defaults, f.name)
            )
        else:
            kind = {"int": validate.parse_int, "float": validate.parse_float, "str": str}[
                f.type if isinstance(f.type, str) else f.type.__name__
            ]
            p.add_argument(flag, type=kind, default=getattr(defaults, f.name))
    p.add_argument("--out", type=validate.path_type, default=DEFAULT_OUT)
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier run's OUT/TASK/cloned/ files (else refused)",
    )
    p.add_argument(
        "--stall-timeout",
        type=validate.parse_float,
        default=watchdog.DEFAULT_STALL_SECONDS,
        metavar="SECONDS",
        help="stop with every thread's stack (exit 3) after this long without "
        f"progress (default {watchdog.DEFAULT_STALL_SECONDS:g}; 0: off); recorded rounds are kept",
    )
    validate.add_debug(p)
    args = vars(p.parse_args(argv))
    out, stall, force = args.pop("out"), args.pop("stall_timeout"), args.pop("force")
    args.pop("debug")
    watchdog.check_stall_seconds(stall)
    config = ImitateConfig(**args)
    check_outputs(config, out, force)
    return config, out, stall, force


def check_outputs(config: ImitateConfig, out: Path, force: bool) -> None:
    """--out writable now (not after the demonstrations), an earlier run's clone kept unless
    --force, and the recordings a run would reuse readable."""
    validate.writable_folder(out, "--out")
    folder = out / config.task / CELL
    if folder.exists() and not folder.is_dir():
        raise validate.BadInput(f"--out: {folder} is a file, expected a folder")
    earlier = [name for name in CLONED_FILES if (folder / name).exists()]
    if earlier and not force:
        raise validate.BadInput(
            f"{folder} holds an earlier run's {', '.join(earlier)}: pass --force to "
            "replace them, or another --out"
        )
    recordings = [out / config.task / "demos.npz"]
    recordings += [out / config.task / f"dagger_{k}.npz" for k in range(config.dagger_rounds)]
    for path in recordings:
        if path.exists():
            _check_recording(path)


def _check_recording(path: Path) -> None:
    """A recording a run would reuse or replace opens, with its JSON meta (what it was made with)."""
    try:
        with np.load(path) as f:
            meta = json.loads(str(f["meta"]))
    except Exception as exc:  # a truncated zip, no meta, not JSON: several types
        raise validate.BadInput(
            f"{path} is not a recording of experiments.imitate ({type(exc).__name__}): "
            "delete it to record it again"
        ) from None
    if not isinstance(meta, dict):
        raise validate.BadInput(
            f"{path} is not a recording of experiments.imitate (its meta is not an object): "
            "delete it to record it again"
        )


def main(argv=None) -> int:
    try:
        config, out, stall, _ = parse(argv)
    except ValueError as exc:
        return validate.refuse(exc, argv)
    with watchdog.Watchdog("experiments.imitate", stall):
        run(config, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
