"""Env throughput: the MICO `lift` env (reward included) vs a bare `mjx.step` scan vs CPU MuJoCo.

For each batch size: control steps/s and physics steps/s of `BatchedAutoReset(lift env)` with
random actions, beside `jit(scan(vmap(mjx.step)))` of the same model at the same batch from the
start states with the arm at rest (their ratio, `overhead_x`, is mostly what moving the arm costs
the solver: `--parts` times the env's own work apart, 2 % of a step on an H100), and beside CPU
MuJoCo's `mujoco.rollout` on all cores of the same machine.

    python -m benchmarks.bench_env                      # CPU defaults
    python -m benchmarks.bench_env --batches 1024,4096,16384 --steps 20
    python -m benchmarks.bench_env --physics mjcf,spheres_3   # settings' cost, one run

With several `--physics` settings (names of `experiments.studies.physics_failures.SETTINGS`) every row
also gets `ctrl_sps_vs_first`: its env throughput over the first setting's at the same batch.

`--parts` adds, per batch, the ms of one control step's parts on the states the timed rollout
reached: the auto-reset step, the env step without it (= control + physics + finish), the servo
targets (`control`), the substeps alone (`MicoGraspEnv.substeps`), `finish` alone (contacts, grasp
quality, reward, observation) and the fresh episodes the auto-reset computes for every env
(`next_episode`).
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import mujoco
import numpy as np
from mujoco import mjx

from benchmarks.common import (
    comma_choices,
    compile_concurrently,
    environment_record,
    print_table,
    time_fn,
    write_json,
)
from pghrl_jax.envs.registry import make_env
from pghrl_jax.envs.solver_settings import env_with_settings
from pghrl_jax.envs.wrappers import BatchedAutoReset


def env_rollout(env, batch: int, steps: int):
    """`steps` control steps of the auto-reset env with random actions: (jitted fn, its args)."""
    benv = BatchedAutoReset(env, batch)
    state = jax.jit(benv.reset)(jax.random.PRNGKey(0))

    def rollout(state, key):
        def body(carry, k):
            s = carry
            a = jax.random.uniform(k, (batch, env.action_size), minval=-1, maxval=1)
            return benv.step(s, a), ()

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state

    return jax.jit(rollout), (state, jax.random.PRNGKey(1))


def bare_rollout(env, batch: int, physics_steps: int):
    """`physics_steps` of a bare vmapped `mjx.step` scan from the env's start states (in the
    capped layout where the env caps its contacts: `EnvConfig.max_contacts`)."""
    mx = env.mjx_model
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    cap = getattr(env, "_cap", None)
    if cap is not None:
        mx, states = cap.model(mx), states.replace(data=jax.vmap(cap.to_capped)(states.data))

    def rollout(d):
        def body(d, _):
            return jax.vmap(lambda x: mjx.step(mx, x))(d), ()

        d, _ = jax.lax.scan(body, d, None, length=physics_steps)
        return d

    return jax.jit(rollout), (states.data,)


def parts_ms(env, state, repeats: int) -> dict:
    """Median ms of each part of one control step at ``state`` (a ``BatchedAutoReset`` state),
    keyed ``ms_<part>``, each part fed what the one before it made; and physics' share of the
    auto-reset step. The parts compile concurrently, on shapes, before any is timed."""
    batch = state.obs.shape[0]
    info = dict(state.info)
    info.pop("final_obs", None)
    plain = state.replace(info=info)
    action = jax.random.uniform(
        jax.random.PRNGKey(2), (batch, env.action_size), minval=-1, maxval=1
    )
    keys = jax.random.split(jax.random.PRNGKey(3), batch)
    control = jax.jit(jax.vmap(env.control))
    physics = jax.jit(jax.vmap(lambda s, d: env.substeps(env.model_for(s.info), d)))
    data_s, clean_s, bad_s = jax.eval_shape(control, plain, action)
    reached_s = jax.eval_shape(physics, plain, data_s)
    programs = {
        "autoreset_step": (jax.jit(BatchedAutoReset(env, batch).step), (state, action)),
        "env_step": (jax.jit(jax.vmap(env.step)), (plain, action)),
        "control": (control, (plain, action)),
        "physics": (physics, (plain, data_s)),
        "finish": (jax.jit(jax.vmap(env.finish)), (plain, reached_s, clean_s, bad_s)),
        "next_episode": (jax.jit(jax.vmap(env.next_episode)), (keys, info["params"], plain)),
    }
    compiled = compile_concurrently(
        [lambda f=f, a=a: f.lower(*a).compile() for f, a in programs.values()]
    )
    run = {name: fn for name, (fn, _) in zip(programs, compiled)}
    data, clean, bad = run["control"](plain, action)
    reached = run["physics"](plain, data)
    args = {name: a for name, (_, a) in programs.items()}
    args["physics"], args["finish"] = (plain, data), (plain, reached, clean, bad)
    row = {f"ms_{name}": 1e3 * time_fn(run[name], *args[name], repeats=repeats) for name in run}
    row["physics_share"] = row["ms_physics"] / row["ms_autoreset_step"]
    return row


def bench_cpu_mujoco(env, batch: int, physics_steps: int, nthread: int) -> float:
    from mujoco import rollout

    m = env.mj_model
    d = mujoco.MjData(m)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    qpos, ctrl0 = jax.device_get(
        (states.data.qpos, states.data.ctrl)
    )  # one transfer, not 2 per env
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init = []
    for i in range(batch):
        d.qpos[:] = qpos[i]
        d.qvel[:] = 0
        d.ctrl[:] = ctrl0[i]
        s = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, s, spec)
        init.append(s)
    init = np.stack(init)
    ctrl = np.repeat(ctrl0[:, None, :], physics_steps, axis=1)
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    rollout.rollout(m, datas, init, ctrl[:, :2], initial_warmstart=None)  # warm the pool
    t0 = time.perf_counter()
    rollout.rollout(m, datas, init, ctrl)
    return time.perf_counter() - t0


def main(argv=None):
    on_gpu = jax.devices()[0].platform == "gpu"
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--task", default="lift")
    p.add_argument("--variant", default="pghrl")
    p.add_argument("--batches", default="1024,4096,16384" if on_gpu else "1,16,64,128")
    p.add_argument("--steps", type=int, default=20, help="control steps per timed rollout")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--cpu-threads", type=int, default=os.cpu_count())
    p.add_argument("--no-cpu-mujoco", action="store_true")
    p.add_argument("--physics", default="mjcf", help="comma-separated SolverSettings names")
    p.add_argument("--parts", action="store_true", help="also time a control step's parts")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    from experiments.studies.physics_failures import SETTINGS

    names = comma_choices(p, args.physics, SETTINGS, "--physics")
    base = make_env(args.task, args.variant)
    record = environment_record()
    rows = []
    out = args.out or f"benchmarks/results/env_{record['platform']}.json"
    batches = [int(b) for b in args.batches.split(",")]
    for name in names:
        settings, overrides = SETTINGS[name]
        env = make_env(args.task, args.variant, **overrides) if overrides else base
        env = env_with_settings(env, settings) if settings.changes() else env
        rows += physics_rows(env, name, batches, args, rows, record, out)
    print(f"\n{args.task} env, device {record['device']}")
    print_table(rows, list(rows[-1]))
    print(f"wrote {out}")


def physics_rows(env, name, batches, args, done, record, out) -> list[dict]:
    """The rows of one physics setting, written to ``out`` (with ``done``) after each batch."""
    sub = env.config.n_substeps
    rows = []
    # Compile every program first (concurrently), then time them one at a time.
    programs = [env_rollout(env, b, args.steps) for b in batches]
    programs += [bare_rollout(env, b, args.steps * sub) for b in batches]
    t0 = time.perf_counter()
    compiled = compile_concurrently([lambda f=f, a=a: f.lower(*a).compile() for f, a in programs])
    print(
        f"compiled {len(programs)} programs in {time.perf_counter() - t0:.0f} s "
        f"(each: {', '.join(f'{s:.0f}' for _, s in compiled)} s)",
        flush=True,
    )
    for i, batch in enumerate(batches):
        (f_env, s_env), (f_bare, s_bare) = compiled[i], compiled[len(batches) + i]
        t_env = time_fn(f_env, *programs[i][1], repeats=args.repeats)
        t_bare = time_fn(f_bare, *programs[len(batches) + i][1], repeats=args.repeats)
        row = {
            "physics": name,
            "substeps": sub,
            "batch": batch,
            "env_ctrl_sps": batch * args.steps / t_env,
            "env_phys_sps": batch * args.steps * sub / t_env,
            "bare_phys_sps": batch * args.steps * sub / t_bare,
        }
        row["overhead_x"] = row["bare_phys_sps"] / row["env_phys_sps"]
        row["env_compile_s"], row["bare_compile_s"] = s_env, s_bare
        first = next((r for r in done if r["batch"] == batch), row)
        row["ctrl_sps_vs_first"] = row["env_ctrl_sps"] / first["env_ctrl_sps"]
        if args.parts:  # on the states the rollout reached: the arm in motion, not at rest
            row.update(parts_ms(env, f_env(*programs[i][1]), args.repeats))
        if not args.no_cpu_mujoco:
            t_cpu = bench_cpu_mujoco(env, batch, args.steps * sub, args.cpu_threads)
            row["cpu_mujoco_phys_sps"] = batch * args.steps * sub / t_cpu
        rows.append(row)
        print_table([row], list(row))
        # Written after every batch size, so a run cut short keeps what it measured.
        write_json(
            out,
            {
                "benchmark": "env_throughput",
                "env": record,
                "task": args.task,
                "variant": args.variant,
                "control_steps": args.steps,
                "repeats": args.repeats,
                "cpu_threads": args.cpu_threads,
                "physics": list(dict.fromkeys(r["physics"] for r in done + rows)),
                "rows": done + rows,
                "compile_note": "compile seconds measured while all programs compiled at once",
            },
        )
    return rows


if __name__ == "__main__":
    main()
