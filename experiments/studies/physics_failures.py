"""Where the physics goes invalid: the scripted lift under per-episode friction and mass scales,
per solver / contact / timestep setting, with the quantity that diverged first.

An episode is invalid when the state turns non-finite or a joint speed passes the env's
``max_abs_qvel`` (`MicoGraspEnv.finish`). Each episode draws its hand-cube friction scale and
cube mass scale uniformly from ``--friction`` and ``--mass`` (one compiled program per setting),
so one run gives invalid and success rates per friction / mass bin. For each invalid episode
the dof group with the largest speed at the step it went invalid is counted (arm, fingers,
cube linear, cube angular), beside the largest speed of each group the step before. Per setting
also the jitted env step's time on this machine at the episodes' last step (the cube held:
the solver's hard case), and its ratio to the first setting's.

    python -m experiments.studies.physics_failures --settings mjcf,iterations_8 --episodes 64 --batch 32
    python -m experiments.studies.physics_failures --settings mjcf,iterations_8,dt_0.005 --episodes 512 \
        --batch 256 --friction 0.3,2 --mass 0.5,3

Prints tables and writes JSON (machine, versions, settings, numbers) to
`benchmarks/results/physics_failures_<platform>.json` (or `--out`).
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from experiments.common import comma_choices, print_table, time_fn, write_json
from experiments.studies.engine_agreement import SETTINGS as AGREEMENT_SETTINGS
from pghrl_jax.envs.registry import make_env
from pghrl_jax.envs.scripted import rollout
from pghrl_jax.envs.solver_settings import SolverSettings, env_with_settings
from pghrl_jax.provenance import environment_record

# Candidate settings: (SolverSettings, EnvConfig overrides). "mjcf" is the scene as committed;
# every solver / contact setting of the engine-agreement study, and timestep changes.
SETTINGS = {
    **{name: (settings, {}) for name, settings in AGREEMENT_SETTINGS.items()},
    "dt_0.005": (SolverSettings(), {"sim_dt": 0.005}),
    "dt_0.0125": (SolverSettings(), {"sim_dt": 0.0125}),  # 4 substeps per control step
    "solref_0.04": (SolverSettings(hand_solref=(0.04, 1.0)), {}),
    # The speed levers together: what the physics costs at the cheapest candidate of each kind.
    "ls_4_dt_0.0125": (SolverSettings(ls_iterations=4), {"sim_dt": 0.0125}),
    "fast": (SolverSettings(iterations=6, ls_iterations=4, finger_spheres=2), {"sim_dt": 0.0125}),
}
GROUPS = ("arm", "fingers", "cube_linear", "cube_angular")


def dof_groups(env) -> np.ndarray:
    """Group index (into GROUPS) of every dof: the 6 arm joints, the fingers, the cube's free joint."""
    nv = env.mj_model.nv
    group = np.zeros(nv, int)
    group[env._act_vadr[6:]] = 1
    v = env._obj_vadr
    group[v : v + 3], group[v + 3 : v + 6] = 2, 3
    return group


def run_setting(name: str, episodes: int, batch: int, friction, mass, seed: int) -> dict:
    settings, overrides = SETTINGS[name]
    base = make_env(
        "lift",
        "task_only",
        friction_scale_range=tuple(friction),
        mass_scale_range=tuple(mass),
        **overrides,
    )
    env = env_with_settings(base, settings) if settings.changes() else base
    step = jax.jit(jax.vmap(env.step))
    group = dof_groups(env)
    steps = []  # per batch: list of (qvel, invalid) per step
    scales = []
    last = {}  # the last batch's states and actions at its final step: the cube held, fingers squeezing

    def step_fn(state, action):
        if not steps or len(steps[-1]) == env.episode_length:
            steps.append([])
            scales.append(
                jax.device_get((state.info["physics"]["friction"], state.info["physics"]["mass"]))
            )
        new = step(state, action)
        last.update(state=state, action=action)
        steps[-1].append(jax.device_get((new.data.qvel, new.info["invalid"])))
        return new

    t0 = time.perf_counter()
    got = rollout(env, jax.random.split(jax.random.PRNGKey(seed), episodes), batch, step_fn=step_fn)
    seconds = time.perf_counter() - t0
    qvel = np.concatenate([np.stack([s[0] for s in b], 1) for b in steps])  # (episodes, steps, nv)
    invalid = np.concatenate([np.stack([s[1] for s in b], 1) for b in steps]) > 0.5
    fr = np.concatenate([s[0] for s in scales])
    ms = np.concatenate([s[1] for s in scales])
    bad = invalid.any(1)
    first = {g: 0 for g in GROUPS}
    before = {g: [] for g in GROUPS}
    first_steps = []
    for e in np.flatnonzero(bad):
        t = int(np.argmax(invalid[e]))
        first_steps.append(t)
        speed = np.abs(qvel[e, t])
        first[GROUPS[group[int(np.argmax(speed))]]] += 1
        prev = np.abs(qvel[e, max(t - 1, 0)])
        for g, label in enumerate(GROUPS):
            before[label].append(float(prev[group == g].max()))
    # Timed on held grasps (the solver's hard case; a reset state converges in fewer iterations).
    step_seconds = time_fn(step, last["state"], last["action"])
    return {
        "setting": name,
        "changes": settings.changes(),
        "env_overrides": overrides,
        "episodes": int(episodes),
        "invalid_pct": 100.0 * float(bad.mean()),
        "success_pct": 100.0 * float(got["success"].mean()),
        "dropped_pct": 100.0 * float(got["dropped"].mean()),
        "first_diverging": first,
        "first_invalid_step_median": float(np.median(first_steps)) if first_steps else None,
        "max_speed_step_before_median": {
            g: float(np.median(v)) if v else None for g, v in before.items()
        },
        "per_episode": {
            "friction": fr.tolist(),
            "mass": ms.tolist(),
            "invalid": bad.astype(int).tolist(),
            "success": got["success"].astype(int).tolist(),
        },
        "rollout_seconds": seconds,
        "step_seconds": step_seconds,
        "batch": batch,
    }


def binned(row: dict, key: str, edges) -> list[dict]:
    """Invalid and success rates per bin of the episodes' ``key`` scale."""
    values = np.asarray(row["per_episode"][key])
    invalid = np.asarray(row["per_episode"]["invalid"])
    success = np.asarray(row["per_episode"]["success"])
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (values >= lo) & (values < hi)
        if m.any():
            out.append(
                {
                    "setting": row["setting"],
                    key: f"{lo:g}-{hi:g}",
                    "episodes": int(m.sum()),
                    "invalid_pct": 100.0 * float(invalid[m].mean()),
                    "success_pct": 100.0 * float(success[m].mean()),
                }
            )
    return out


def _pair(text: str) -> tuple[float, float]:
    lo, hi = (float(x) for x in text.split(","))
    if not 0 < lo <= hi:
        raise argparse.ArgumentTypeError(f"expected LO,HI with 0 < LO <= HI, got {text}")
    return lo, hi


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--settings", default="mjcf", help=f"comma list from {list(SETTINGS)}")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument(
        "--friction", type=_pair, default=(0.3, 2.0), help="hand-cube friction scale range"
    )
    p.add_argument("--mass", type=_pair, default=(1.0, 1.0), help="cube mass scale range")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out")
    args = p.parse_args(argv)
    names = comma_choices(p, args.settings, SETTINGS, "--settings")
    if args.episodes < 1 or args.batch < 1:
        p.error("--episodes and --batch must be >= 1")
    rows = []
    for n in names:  # each setting's line as it finishes: a cut-short run keeps what it measured
        rows.append(run_setting(n, args.episodes, args.batch, args.friction, args.mass, args.seed))
        r = rows[-1]
        print(
            f"{n}: {r['invalid_pct']:.2f} % invalid, {r['success_pct']:.1f} % success of {r['episodes']} "
            f"episodes, step {1e3 * r['step_seconds']:.2f} ms ({r['rollout_seconds']:.0f} s)",
            flush=True,
        )
    for r in rows:
        r["step_seconds_vs_first"] = r["step_seconds"] / rows[0]["step_seconds"]
    print_table(
        [
            {
                **{
                    k: r[k]
                    for k in (
                        "setting",
                        "episodes",
                        "invalid_pct",
                        "success_pct",
                        "dropped_pct",
                        "first_invalid_step_median",
                        "step_seconds",
                        "step_seconds_vs_first",
                    )
                },
                **{f"first_{g}": r["first_diverging"][g] for g in GROUPS},
            }
            for r in rows
        ],
        [
            "setting",
            "episodes",
            "invalid_pct",
            "success_pct",
            "dropped_pct",
            "first_invalid_step_median",
            *[f"first_{g}" for g in GROUPS],
            "step_seconds",
            "step_seconds_vs_first",
        ],
    )
    tables = {}
    for key, (lo, hi) in (("friction", args.friction), ("mass", args.mass)):
        if hi > lo:
            edges = np.linspace(lo, hi, 5)
            tables[key] = [b for r in rows for b in binned(r, key, edges)]
            print()
            print_table(tables[key], ["setting", key, "episodes", "invalid_pct", "success_pct"])
    payload = {
        "benchmark": "physics_failures",
        "machine": environment_record(),
        "task": "lift",
        "friction_range": list(args.friction),
        "mass_range": list(args.mass),
        "seed": args.seed,
        "rows": rows,
        "binned": tables,
    }
    platform = jax.devices()[0].platform
    path = write_json(args.out or f"benchmarks/results/physics_failures_{platform}.json", payload)
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
