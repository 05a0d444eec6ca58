"""How well a lift policy still grasps at the start of relocate/align fine-tuning, per normaliser.

The fine-tuned actor starts as the lift actor, frozen while fresh critics warm up; what it sees
depends on how the inherited observation normaliser is treated (TD3Config.finetune_refit_rms,
finetune_normalizer_count). This evaluates the lift policy files of a results folder on the new
task, deterministically, under the stored normaliser and under the refit of the misfit features
(normalizer_refit_misfits on the new task's reset observations), and reports the fraction of
episodes that end lifted / held, success, and the hand-object distance.

    python -m experiments.studies.finetune_start --lift-from results/2026-12-lift-paper-h200 --tasks relocate,align \\
        --variants pghrl,task_only --seeds 3 --episodes 16
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np

from experiments.common import POLICY_FILE, print_table, write_json
from experiments.config import TRAINING_SIDE
from pghrl_jax.envs.registry import make_env
from pghrl_jax.provenance import environment_record
from pghrl_jax.td3.checkpoint import load_policy, policy_template
from pghrl_jax.td3.config import td3_preset
from pghrl_jax.td3.evaluate import evaluate
from pghrl_jax.td3.networks import make_networks
from pghrl_jax.td3.normalizer import normalizer_refit_misfits

METRICS = ("lifted", "held", "success", "dist_obj_hand")


def lift_policy(path: Path, env, config, seeds: int):
    """The first ``seeds`` seeds' actors and normalisers of a lift policy file."""
    actor, norm = load_policy(
        str(path),
        *policy_template(
            make_networks(config, env.observation_size, env.action_size), env.observation_size
        ),
    )
    available = jax.tree_util.tree_leaves(actor)[0].shape[0]
    if seeds > available:
        raise SystemExit(f"{path} holds {available} seeds; asked for {seeds}")
    first = lambda tree: jax.tree_util.tree_map(lambda a: a[:seeds], tree)  # noqa: E731
    return first(actor), first(norm)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--lift-from",
        default="results/2026-12-lift-paper-h200",
        help=f"results folder with lift/<variant>/{POLICY_FILE}",
    )
    p.add_argument("--tasks", default="relocate,align")
    p.add_argument("--variants", default="pghrl,task_only")
    p.add_argument("--seeds", type=int, default=3, help="first N seeds of each policy file")
    p.add_argument("--episodes", type=int, default=16, help="per seed")
    p.add_argument(
        "--refit-rms",
        type=float,
        default=4.0,
        help="the refit rule's threshold (TD3Config.finetune_refit_rms)",
    )
    p.add_argument("--reset-batch", type=int, default=256, help="reset observations the refit sees")
    p.add_argument("--out", default="benchmarks/results/finetune_start_cpu.json")
    args = p.parse_args(argv)
    config = td3_preset("parallel")
    rows = []
    variants = args.variants.split(",")
    for task in args.tasks.split(","):
        # Reset observations depend on the task, not on the reward variant: drawn once per task.
        keys = jax.random.split(jax.random.PRNGKey(7), args.reset_batch)
        reset_env = make_env(task, variants[0], cube_side_choices=(TRAINING_SIDE,))
        obs = jax.jit(jax.vmap(lambda k: reset_env.reset(k).obs))(keys)
        for variant in variants:
            path = Path(args.lift_from) / "lift" / variant / POLICY_FILE
            if not path.is_file():
                raise SystemExit(
                    f"no lift policy file {path} (committed results' policy files may be in git history:"
                    " results/README.md says which commit holds each folder's)"
                )
            env = make_env(task, variant, cube_side_choices=(TRAINING_SIDE,))
            actor, stored = lift_policy(path, env, config, args.seeds)
            refit = jax.vmap(lambda n: normalizer_refit_misfits(n, obs, args.refit_rms))(stored)
            refitted = sorted(
                {int(f) for _, f in np.argwhere(np.asarray(refit.mean != stored.mean))}
            )
            for name, norm in (("stored", stored), ("refit", refit)):
                r = jax.device_get(
                    evaluate(
                        env,
                        actor,
                        norm,
                        num_episodes=args.episodes,
                        rng=jax.random.PRNGKey(1),
                        config=config,
                    )
                )
                row = {
                    "task": task,
                    "variant": variant,
                    "normaliser": name,
                    "cube_side": TRAINING_SIDE,
                    "refitted_features": refitted if name == "refit" else [],
                }
                for m in METRICS:
                    row[m] = float(np.mean(r[m]))
                    row[m + "_per_seed"] = [round(float(v), 3) for v in np.asarray(r[m])]
                rows.append(row)
                print_table([row], ["task", "variant", "normaliser", *METRICS])
    print_table(rows, ["task", "variant", "normaliser", "refitted_features", *METRICS])
    payload = {
        "benchmark": "finetune_start",
        "machine": environment_record(),
        "lift_from": args.lift_from,
        "seeds": args.seeds,
        "episodes_per_seed": args.episodes,
        "refit_rms": args.refit_rms,
        "reset_batch": args.reset_batch,
        "rows": rows,
    }
    print("wrote", write_json(args.out, payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
