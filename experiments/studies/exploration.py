"""Whether exploration noise reaches a grasp from where a trained policy goes: the policy's own
episodes with the trainer's exploration noise added, white or correlated (`pghrl_jax.td3.
exploration`, `TD3Config.exploration_noise_correlation`), counting the episodes in which the
cube became graspable or was lifted at any step.

A seed that hovers with its fingers open (docs/research_log.md) learns to grasp only if its
noisy episodes ever grasp: this measures how often they do under each noise, at the scene's own
physics, on MJX (the engine training runs on).

    python -m experiments.studies.exploration results/2026-12-25-study-gpu/lift/pghrl_pbrs \
        --seeds 0,1 --episodes 64 --correlations 0,0.9,0.95 --stds 0.2,0.4

Prints the table and writes JSON (machine, versions, numbers) to
`benchmarks/results/exploration_<platform>.json` (or `--out`).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments import play
from experiments.common import print_table, seed_indices, write_json
from experiments.config import TRAINING_SIDE
from experiments.studies.sensitivity import NOMINAL
from pghrl_jax.provenance import environment_record
from pghrl_jax.td3.exploration import next_noise


def rollout_fn(setup: play.Setup, episodes: int):
    """jit ``(actor, normalizer, key, correlation, std) -> per-step metrics`` of one seed's
    ``episodes`` (one program for every noise: correlation and std are runtime values)."""
    env, policy = setup.env, setup.policy
    length = env.config.episode_length or 100
    shape = (episodes, env.action_size)

    def run(actor, normalizer, key, correlation, std):
        reset_key, noise_key, key = jax.random.split(key, 3)
        state = jax.vmap(env.reset)(jax.random.split(reset_key, episodes))
        # Stationary at the start, as the trainer's process is once it runs.
        noise = jax.random.normal(noise_key, shape)

        def step(carry, step_key):
            state, noise, alive = carry
            noise = next_noise(noise, step_key, shape, correlation)
            act = jax.vmap(lambda o: policy(actor, normalizer, o))(state.obs)
            state = jax.vmap(env.step)(state, jnp.clip(act + std * noise, -1.0, 1.0))
            m = state.metrics
            out = {k: alive * m[k] for k in ("graspable", "lifted", "success", "object_height")}
            out["invalid"] = alive * state.info["invalid"]
            return (state, noise, alive * (1.0 - state.done)), out

        alive = jnp.ones((episodes,), jnp.float32)
        keys = jax.random.split(key, length)
        return jax.lax.scan(step, (state, noise, alive), keys)[1]

    return jax.jit(run)


def noise_row(run, setup: play.Setup, index: int, correlation: float, std: float, key) -> dict:
    """One seed's episodes under one noise: the share that were graspable / lifted at any step."""
    pick = lambda t: jax.tree_util.tree_map(lambda x: x[index], t)  # noqa: E731
    out = jax.device_get(
        run(pick(setup.actor), pick(setup.normalizer), key, jnp.float32(correlation), std)
    )
    highest = np.asarray(out.pop("object_height")).max(axis=0)  # the cube's bottom, per episode
    ever = {k: np.asarray(v).max(axis=0) > 0.5 for k, v in out.items()}
    return {
        "seed": setup.seed_labels[index],
        "correlation": correlation,
        "std": std,
        "graspable_ever": float(ever["graspable"].mean()),
        "lifted_ever": float(ever["lifted"].mean()),
        "success_ever": float(ever["success"].mean()),
        # Over the episodes: how high the cube's bottom got at most (lifted: above 10 mm).
        "cube_bottom_max_mm_median": float(1000 * np.median(highest)),
        "cube_bottom_max_mm_p90": float(1000 * np.percentile(highest, 90)),
        "invalid": int(ever["invalid"].sum()),
    }


def _floats(p: argparse.ArgumentParser, text: str, name: str, lo: float, hi: float) -> list:
    try:
        values = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        p.error(f"{name}: expected comma-separated numbers, got {text!r}")
    if not values or not all(lo <= v < hi for v in values):
        p.error(f"{name}: expected values in [{lo}, {hi}), got {text!r}")
    return values


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cell", type=Path, help="a cell folder <results>/<task>/<variant>")
    p.add_argument("--seeds", default="0", help="comma list of seed indices in the policy file")
    p.add_argument("--episodes", type=int, default=64, help="episodes per seed and noise")
    p.add_argument("--correlations", default="0,0.9,0.95", help="AR(1) coefficients, in [0, 1)")
    p.add_argument("--stds", default="0.2,0.4", help="noise std (the preset draws 0.05-0.4)")
    p.add_argument("--seed", type=int, default=0, help="the episodes' and noises' key")
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    correlations = _floats(p, args.correlations, "--correlations", 0.0, 1.0)
    stds = _floats(p, args.stds, "--stds", 0.0, 10.0)
    seeds = seed_indices(p, args.seeds)
    try:
        source, scene = play.cell_source(args.cell)
        # The scene's own physics: no randomisation, no observation noise.
        source = dataclasses.replace(source, env_fields={**source.env_fields, **NOMINAL})
        setup = play.build(
            source, argparse.Namespace(seed_index=0, all_seeds=True), (TRAINING_SIDE,), scene
        )
        setup = play.select_seeds(setup, seeds, source.policy_path)
    except play.PlayError as exc:
        p.error(str(exc))
    machine = environment_record()
    out = args.out or Path("benchmarks/results") / f"exploration_{machine['platform']}.json"
    result = {
        "benchmark": "exploration",
        "machine": machine,
        "cell": str(args.cell),
        "scene": source.scene_sha256,
        "episodes_per_seed": args.episodes,
        "key": args.seed,
        "rows": [],
    }
    run = rollout_fn(setup, args.episodes)
    key = jax.random.PRNGKey(args.seed)  # every noise sees the same episodes
    for index in range(len(seeds)):  # the selected seeds, in the order asked
        for correlation in correlations:
            for std in stds:
                t0 = time.perf_counter()
                row = noise_row(run, setup, index, correlation, std, key)
                row["seconds"] = time.perf_counter() - t0
                result["rows"].append(row)
                write_json(out, result)  # each row as it ends: a cut-short run keeps them
                print(
                    f"{row['seed']} correlation {correlation} std {std}: graspable "
                    f"{100 * row['graspable_ever']:.0f} %, lifted {100 * row['lifted_ever']:.0f} %",
                    flush=True,
                )
    print_table(
        [
            {
                "seed": r["seed"],
                "correlation": r["correlation"],
                "std": r["std"],
                "graspable_ever_%": round(100 * r["graspable_ever"], 1),
                "lifted_ever_%": round(100 * r["lifted_ever"], 1),
                "success_ever_%": round(100 * r["success_ever"], 1),
                "bottom_max_mm_p50/p90": f"{r['cube_bottom_max_mm_median']:.1f}/"
                f"{r['cube_bottom_max_mm_p90']:.1f}",
                "invalid": r["invalid"],
            }
            for r in result["rows"]
        ],
        [
            "seed",
            "correlation",
            "std",
            "graspable_ever_%",
            "lifted_ever_%",
            "success_ever_%",
            "bottom_max_mm_p50/p90",
            "invalid",
        ],
    )
    print("wrote", out)
    return result


if __name__ == "__main__":
    main()
