"""What each reward variant pays along the scripted expert's lift, phase by phase, against what it
pays for hovering: where a variant's reward dips on the way from the pre-grasp pose to the lifted
cube, a policy that has found the pre-grasp pose loses reward by grasping, and seeds can stay put.

The expert (`envs.scripted`) moves above the cube, down around it with the fingers open (the
cube's centre near H, the grasp point, where r_dist pays its maximum), closes the fingers, lifts
and holds. Every env step's raw terms and gates are recorded once (`reward/<term>`,
`gate/<gate>`: the same for every variant) and each variant's reward is computed from them as
`rewards.compute_reward` does (shaping: gamma * Phi(s') - Phi(s), no first-step bonus).

- ``hover``: the variant's reward a step for holding the last pre-grasp state (fingers still
  open) forever: its direct terms there, plus (gamma - 1) Phi there for shaped terms.
- ``close`` / ``lift`` / ``hold``: the mean reward a step over those phases;
- ``dip``: the lowest mean over 5 steps of closing and lifting, minus ``hover`` (< 0: grasping
  pays less than hovering on the way up).

    python -m experiments.studies.reward_path --episodes 16
    python -m experiments.studies.reward_path --variants pghrl_off_table,pghrl_staged,task_only

Prints the table and writes JSON (machine, versions, numbers) to
`benchmarks/results/reward_path_<platform>.json` (or `--out`).
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from experiments.common import comma_choices, print_table, write_json
from pghrl_jax.envs import scripted
from pghrl_jax.envs.registry import make_env
from pghrl_jax.provenance import environment_record
from pghrl_jax.rewards import RewardConfig, variant_params
from pghrl_jax.rewards.gates import GATE_NAMES
from pghrl_jax.rewards.terms import TERM_NAMES
from pghrl_jax.rewards.variants import VARIANTS

PHASES = {
    "close": (scripted.DOWN_END, scripted.CLOSE_END),
    "lift": (scripted.CLOSE_END, scripted.LIFT_END),
}
WINDOW = 5  # steps over which the dip is averaged (one step's contact flicker is not a plateau)


def record_path(episodes: int, batch: int, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The expert's lift at the scene's own physics: every step's raw terms and gates
    (episodes, steps), and each episode's success."""
    env = make_env("lift", "pghrl")
    step = jax.jit(jax.vmap(env.step))
    keys = [f"reward/{t}" for t in TERM_NAMES] + [f"gate/{g}" for g in GATE_NAMES]
    batches: list[list[dict]] = []

    def step_fn(state, action):
        if not batches or len(batches[-1]) == env.episode_length:
            batches.append([])
        new = step(state, action)
        batches[-1].append(jax.device_get({k: new.metrics[k] for k in keys}))
        return new

    got = scripted.rollout(
        env, jax.random.split(jax.random.PRNGKey(seed), episodes), batch, step_fn=step_fn
    )
    path = {k: np.concatenate([np.stack([s[k] for s in b], 1) for b in batches]) for k in keys}
    return path, np.asarray(got["success"])


HOVER_STEP = scripted.DOWN_END - 1  # the last pre-grasp step: fingers open around the cube


def variant_rewards(
    path: dict[str, np.ndarray], name: str, config: RewardConfig, hover_step: int = HOVER_STEP
) -> dict:
    """The variant's reward at every recorded step (episodes, steps) and its reward a step for
    holding the state of ``hover_step`` forever."""
    params = variant_params(name, config)
    raw = np.stack([path[f"reward/{t}"] for t in TERM_NAMES], -1)  # (E, T, terms)
    gates = np.stack([path[f"gate/{g}"] for g in GATE_NAMES], -1)  # (E, T, gates)
    gate_value = np.einsum("etg,ng->etn", gates, params.gate)
    contribution = np.where(params.weight != 0, params.weight * gate_value * raw, 0.0)
    potential = (contribution * params.potential).sum(-1)
    direct = (contribution * (1.0 - params.potential)).sum(-1)
    previous = np.concatenate([potential[:, :1], potential[:, :-1]], axis=1)
    has = float(params.potential.max())
    reward = direct + has * (config.shaping_gamma * potential - previous)
    h = hover_step
    hover = direct[:, h] + has * (config.shaping_gamma - 1.0) * potential[:, h]
    return {"reward": reward, "hover": hover}


def summarize(name: str, rewards: dict) -> dict:
    r, hover = rewards["reward"], rewards["hover"]
    lo, hi = PHASES["close"][0], PHASES["lift"][1]
    windows = np.stack([r[:, t : t + WINDOW].mean(1) for t in range(lo, hi - WINDOW + 1)], 1)
    row = {"variant": name, "hover": float(hover.mean())}
    for phase, (a, b) in PHASES.items():
        row[phase] = float(r[:, a:b].mean())
    row["hold"] = float(r[:, scripted.LIFT_END :].mean())
    row["dip"] = float((windows.min(1) - hover).mean())
    row["episodes_dipping"] = float((windows.min(1) < hover).mean())
    return row


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma list of variants")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out")
    args = p.parse_args(argv)
    names = comma_choices(p, args.variants, VARIANTS, "--variants")
    if args.episodes < 1 or args.batch < 1:
        p.error("--episodes and --batch must be >= 1")
    path, success = record_path(args.episodes, args.batch, args.seed)
    config = RewardConfig()
    rows = [summarize(v, variant_rewards(path, v, config)) for v in names]
    print(f"scripted lift, {args.episodes} episodes, {100 * success.mean():.0f} % success")
    print_table(rows, list(rows[0]))
    record = environment_record()
    out = args.out or f"benchmarks/results/reward_path_{record['platform']}.json"
    write_json(
        out,
        {
            "study": "reward_path",
            "env": record,
            "episodes": args.episodes,
            "seed": args.seed,
            "expert_success": float(success.mean()),
            "phases": {**PHASES, "hover_step": HOVER_STEP, "dip_window": WINDOW},
            "rows": rows,
        },
    )
    print(f"wrote {out}")
    return rows


if __name__ == "__main__":
    main()
