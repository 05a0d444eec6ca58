"""Play a trained policy: deterministic episodes, success per cube size, and a video.

    python -m experiments.play results/<folder>/lift/pghrl_squeeze --episodes 16 --video lift.gif

The argument is a cell folder (``<results>/<task>/<variant>/`` with ``policy.msgpack``; TD3 and
env settings come from ``<results>/config.json``) or a policy file (then ``--task`` and
``--td3-preset`` unless such a config lies beside it or two folders up). A policy trained on
another MJCF scene plays on that scene where ``mjcf/archive/`` keeps it, and is refused
otherwise. The episodes are ``td3.evaluate``'s (numbered: the sizes take turns, the training
size first), with the sweep's final-evaluation key unless ``--rng``.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: offscreen rendering

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments import validate, watchdog
from experiments.common import FINAL_EVAL_RNG, POLICY_FILE  # FINAL_EVAL_RNG: the sweep's episodes
from experiments.config import TRAINING_SIDE, size_label

CONFIG_FILE = "config.json"
TABLE_METRICS = (("success", "success %"), ("success_strict", "strict %"), ("dropped", "dropped %"))
# Set by the evaluation, not taken from the saved env config.
ENV_FIELDS_SET_HERE = ("task", "cube_side_choices", "fixed_cube_side")


class PlayError(ValueError):
    """A bad argument or a policy that cannot be played here: one line for the user."""


@dataclasses.dataclass(frozen=True)
class Source:
    """Where the policy came from and what it was trained with."""

    policy_path: Path
    task: str
    variant: str
    td3: Any  # TD3Config
    env_fields: dict[str, Any]  # the saved EnvConfig, less ENV_FIELDS_SET_HERE
    scene_sha256: str | None  # None: no config recorded the scene
    seeds: tuple[int, ...] | None  # the trained seeds' numbers, when done.json names them


@dataclasses.dataclass(frozen=True)
class Setup:
    env: Any
    td3: Any
    policy: Callable
    actor: Any  # leading seed axis: the seeds played
    normalizer: Any
    seed_labels: tuple[str, ...]
    film_index: int  # which of the played seeds the video shows


@dataclasses.dataclass(frozen=True)
class Played:
    outcomes: dict[str, np.ndarray]  # metric -> (seeds, episodes), cube_side included
    invalid: np.ndarray  # (seeds, episodes): ended by non-finite physics, left out of the rates
    films: list  # render.Trajectory per filmed episode, of seed Setup.film_index


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The arguments, every one checked (PlayError on a bad one), before any file is read."""
    p = validate.Parser(
        prog=validate.prog("experiments.play"), description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "source",
        type=validate.path_type,
        help="a cell folder <results>/<task>/<variant> or a policy file",
    )
    p.add_argument("--task", help="the task (default: the cell's)")
    p.add_argument(
        "--variant",
        help="the reward variant for the episode returns (default: the cell's, "
        "else task_only; success does not depend on it)",
    )
    p.add_argument(
        "--td3-preset", help="TD3 preset of a policy file without a config (network sizes)"
    )
    p.add_argument(
        "--episodes",
        type=validate.parse_int,
        default=16,
        help="episodes per cube size (default 16)",
    )
    p.add_argument(
        "--seed-index",
        type=validate.parse_int,
        default=0,
        help="which trained seed of the file to play and film (default 0)",
    )
    p.add_argument(
        "--all-seeds",
        action="store_true",
        help="play every seed of the file (the table pools them; the video shows --seed-index)",
    )
    p.add_argument(
        "--sizes",
        type=_percentages,
        default=(-5.0, 0.0, 5.0),
        help=f"cube sizes in percent of {TRAINING_SIDE} m, comma-separated (default -5,0,5)",
    )
    p.add_argument(
        "--rng",
        type=validate.parse_int,
        default=FINAL_EVAL_RNG,
        help="episode key (default: the sweep's)",
    )
    p.add_argument(
        "--video",
        type=validate.path_type,
        help="write a video (.mp4 or .gif) of the chosen episodes",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --video file")
    p.add_argument(
        "--video-episodes",
        type=_indices,
        default=(0,),
        help="episode numbers to film, comma-separated (default 0, at the first size)",
    )
    p.add_argument("--width", type=validate.parse_int, default=320)
    p.add_argument("--height", type=validate.parse_int, default=240)
    p.add_argument("--camera", default="front")
    p.add_argument(
        "--shadows",
        action="store_true",
        help="draw shadows and reflections (6x slower frames with software GL)",
    )
    p.add_argument(
        "--physics", choices=tuple(PHYSICS), default="mjx", help="which engine steps the episodes"
    )
    p.add_argument(
        "--stall-timeout",
        type=validate.parse_float,
        default=watchdog.DEFAULT_STALL_SECONDS,
        metavar="SECONDS",
        help="stop with every thread's stack (exit 3) after this long without progress "
        f"(default {watchdog.DEFAULT_STALL_SECONDS:g}; 0: off)",
    )
    validate.add_debug(p)
    try:
        args = p.parse_args(argv)
        check_arguments(args)
    except ValueError as exc:
        raise PlayError(str(exc)) from None
    return args


def check_arguments(args: argparse.Namespace) -> None:
    """Each number in range by the rule its kind has in every command; the video's path
    writable now, not after the episodes and the rendering."""
    from experiments.render import VideoWriterMissing, check_video_path
    from pghrl_jax.envs.config import TASKS
    from pghrl_jax.rewards import VARIANTS
    from pghrl_jax.td3.config import PRESETS as TD3_PRESETS

    watchdog.check_stall_seconds(args.stall_timeout)
    validate.episodes(args.episodes, "--episodes")
    validate.integer(args.seed_index, "--seed-index", 0, validate.MAX_SEEDS - 1)
    validate.seed(args.rng, "--rng")
    validate.count(args.width, "--width", validate.MAX_PIXELS)
    validate.count(args.height, "--height", validate.MAX_PIXELS)
    if args.task is not None:
        validate.choice(args.task, "--task", TASKS)
    if args.variant is not None:
        validate.choice(args.variant, "--variant", sorted(VARIANTS))
    if args.td3_preset is not None:
        validate.choice(args.td3_preset, "--td3-preset", sorted(TD3_PRESETS))
    num_episodes = args.episodes * len(args.sizes)
    if args.video is None:
        return
    if args.physics != "mjx":
        raise PlayError("--video films MJX's episodes; leave out --video with --physics mujoco")
    if any(e >= num_episodes for e in args.video_episodes):
        raise PlayError(
            f"--video-episodes {list(args.video_episodes)}: the episodes are numbered 0..{num_episodes - 1}"
        )
    source = args.source / POLICY_FILE if args.source.is_dir() else args.source
    inputs = [source, source.parent / "done.json", *filter(None, [_find_config(source)])]
    validate.output_file(
        args.video, "--video", force=args.force, inputs=inputs, suffixes=(".mp4", ".gif")
    )
    try:
        check_video_path(args.video)  # a missing video writer stops here
    except VideoWriterMissing as exc:
        raise PlayError(str(exc)) from None


def _percentages(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not comma-separated numbers: {text!r}") from None
    bad = [v for v in values if not -50 < v < 50]
    if bad or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(
            f"sizes must be distinct percentages in (-50, 50), got {text!r}"
        )
    return values


def _indices(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not comma-separated integers: {text!r}") from None
    if any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"episode numbers must be >= 0, got {text!r}")
    return values


# ----------------------------------------------------------------- what was trained


# What play reads of a results folder's config.json and a cell's done.json.
CONFIG_SHAPE = {
    "td3?": dict,
    "env?": validate.Each(dict, "tasks", empty=True),
    "scene?": validate.SCENE,
}


def _read_json(path: Path, shape, expected: str) -> dict:
    try:
        return validate.read_json(path, shape, expected)
    except validate.BadInput as exc:
        raise PlayError(str(exc)) from None


def _find_config(policy_path: Path) -> Path | None:
    """The results folder's config.json of a cell's policy file, or one beside the file."""
    for folder in (policy_path.parent, policy_path.parent.parent.parent):
        if (folder / CONFIG_FILE).is_file():
            return folder / CONFIG_FILE
    return None


def resolve_source(args: argparse.Namespace) -> Source:
    from pghrl_jax.rewards import VARIANTS
    from pghrl_jax.td3.config import TD3Config, td3_preset

    path = args.source / POLICY_FILE if args.source.is_dir() else args.source
    if not path.is_file():
        raise PlayError(
            f"{args.source}: no policy file ({POLICY_FILE} in a cell folder, or a file)"
        )
    try:
        validate.policy_file(path)  # a truncated copy stops here, not after the env is built
    except validate.BadInput as exc:
        raise PlayError(str(exc)) from None
    config_path = _find_config(path)
    record = (
        _read_json(config_path, CONFIG_SHAPE, "a sweep's config.json")
        if config_path is not None
        else {}
    )
    cell_task, cell_variant = path.parent.parent.name, path.parent.name
    task = args.task or (cell_task if cell_task in record.get("env", {}) else None)
    if task is None:
        raise PlayError(f"{path}: which task? pass --task (no {CONFIG_FILE} names the cell's)")
    variant = args.variant or (cell_variant if cell_variant in VARIANTS else "task_only")
    if variant not in VARIANTS:
        raise PlayError(f"--variant: unknown {variant!r}; choose from {sorted(VARIANTS)}")
    try:
        td3 = td3_preset(args.td3_preset) if args.td3_preset else TD3Config.from_dict(record["td3"])
    except KeyError:
        raise PlayError(
            f"{path}: no {CONFIG_FILE} with TD3 settings found: pass --td3-preset"
        ) from None
    except (TypeError, ValueError) as exc:
        raise PlayError(f"{config_path}: TD3 settings this code cannot use ({exc})") from None
    env_fields = dict(record.get("env", {}).get(task, {}))
    for name in ENV_FIELDS_SET_HERE:
        env_fields.pop(name, None)
    _check_env_types(env_fields, config_path)
    done_path = path.parent / "done.json"
    done = (
        _read_json(done_path, validate.DONE_JSON, "a cell's done.json")
        if done_path.exists()
        else {}
    )
    scenes = {s for s in (record.get("scene", {}).get("sha256"), done.get("scene_sha256")) if s}
    if len(scenes) > 1:
        raise PlayError(
            f"{path}: {config_path} and {done_path} name different scenes {sorted(scenes)}"
        )
    seeds = tuple(done["seeds"]) if isinstance(done.get("seeds"), list) else None
    return Source(path, task, variant, td3, env_fields, scenes.pop() if scenes else None, seeds)


def _check_env_types(env_fields: dict[str, Any], config_path: Path | None) -> None:
    """The saved env settings' values of their fields' types (unknown fields: ``build`` says)."""
    from pghrl_jax.envs.config import EnvConfig

    known = {f.name for f in dataclasses.fields(EnvConfig)}
    try:
        validate.config_fields(
            EnvConfig,
            [(k, v) for k, v in env_fields.items() if k in known],
            f"{config_path} env field",
        )
    except validate.BadInput as exc:
        raise PlayError(str(exc)) from None


def check_scene(source: Source, mjcf_dir: Path | None = None) -> Path | None:
    """None to play on the scene of ``mjcf_dir`` (None: this checkout's ``mjcf/``), or the scene
    file of the archived scene the policy was trained on (``mjcf/archive/<sha256>/``); PlayError
    when the policy was trained on a scene that is neither."""
    from pghrl_jax.envs.scene import MJCF_DIR, SCENE_FILE, archived_scene, scene_fingerprint

    mjcf_dir = MJCF_DIR if mjcf_dir is None else Path(mjcf_dir)
    here = scene_fingerprint(mjcf_dir / SCENE_FILE)
    if source.scene_sha256 is None or source.scene_sha256 == here:
        return None
    archived = archived_scene(source.scene_sha256, mjcf_dir)
    if archived is None:
        raise PlayError(
            f"{source.policy_path} was trained on MJCF scene {source.scene_sha256}, the scene "
            f"here is {here} and mjcf/archive/ has no copy of it: its observations would mean "
            "something else"
        )
    if scene_fingerprint(archived) != source.scene_sha256:
        raise PlayError(
            f"{archived.parent} does not hold scene {source.scene_sha256}: it was edited"
        )
    print(
        f"note: {source.policy_path} was trained on an earlier scene; it plays on that scene "
        f"({archived.parent})"
    )
    return archived


def cell_source(cell: Path) -> tuple[Source, Path | None]:
    """A cell folder's (or policy file's) source as it was trained, and the scene it plays on:
    for studies that play a committed cell (PlayError on anything it cannot play)."""
    args = argparse.Namespace(source=cell, task=None, variant=None, td3_preset=None)
    source = resolve_source(args)
    return source, check_scene(source)


def select_seeds(setup: Setup, seeds: Sequence[int], policy_path: Path) -> Setup:
    """``setup`` (built with every seed) narrowed to the seed indices ``seeds`` of the policy
    file ``policy_path``, in that order (PlayError for an index the file lacks: JAX indexing
    would clamp it, not fail)."""
    import jax

    if max(seeds) >= len(setup.seed_labels):
        raise PlayError(
            f"--seeds {list(seeds)}: {policy_path} holds seeds 0..{len(setup.seed_labels) - 1}"
        )
    pick = lambda t: jax.tree_util.tree_map(lambda x: x[np.asarray(seeds)], t)  # noqa: E731
    return dataclasses.replace(
        setup,
        actor=pick(setup.actor),
        normalizer=pick(setup.normalizer),
        seed_labels=tuple(setup.seed_labels[i] for i in seeds),
        film_index=0,
    )


def sides_in_turn(sizes: Sequence[float]) -> tuple[float, ...]:
    """Cube sides [m] of sizes in percent, the training size first (the sweep's order)."""
    sides = [round(TRAINING_SIDE * (1 + s / 100), 6) for s in sizes]
    return tuple(sorted(sides, key=lambda side: side != TRAINING_SIDE))


def build(
    source: Source, args: argparse.Namespace, sides: tuple[float, ...], scene: Path | None = None
) -> Setup:
    """The env (on ``scene``, None: this checkout's), the policy and the seeds to play."""
    import jax

    from pghrl_jax.envs.config import EnvConfig
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.td3.checkpoint import load_policy, policy_template
    from pghrl_jax.td3.evaluate import make_policy
    from pghrl_jax.td3.networks import make_networks

    known = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(source.env_fields) - known)
    if unknown:
        raise PlayError(
            f"the saved env settings have fields this code lacks {unknown}: trained with "
            f"another version"
        )
    try:
        env = make_env(
            source.task, source.variant, scene=scene, cube_side_choices=sides, **source.env_fields
        )
    except ValueError as exc:
        raise PlayError(f"env settings rejected: {exc}") from None
    networks = make_networks(source.td3, env.observation_size, env.action_size)
    try:
        actor, normalizer = load_policy(
            str(source.policy_path), *policy_template(networks, env.observation_size)
        )
    except ValueError as exc:
        raise PlayError(str(exc).splitlines()[0]) from None
    count = jax.tree_util.tree_leaves(actor)[0].shape[0]
    numbers = source.seeds if source.seeds and len(source.seeds) == count else tuple(range(count))
    if args.seed_index >= count:
        raise PlayError(
            f"--seed-index {args.seed_index}: {source.policy_path} holds seeds 0..{count - 1}"
        )
    picked = list(range(count)) if args.all_seeds else [args.seed_index]

    def take(tree):
        return jax.tree_util.tree_map(lambda x: x[np.asarray(picked)], tree)

    labels = tuple(f"seed {numbers[i]}" for i in picked)
    return Setup(
        env,
        source.td3,
        make_policy(networks, source.td3),
        take(actor),
        take(normalizer),
        labels,
        picked.index(args.seed_index) if args.seed_index in picked else 0,
    )


# ----------------------------------------------------------------- the episodes, per physics


def play_mjx(setup: Setup, num_episodes: int, rng: int, film: Sequence[int]) -> Played:
    """``td3.evaluate``'s episodes in MJX; the filmed ones replayed for their states, in a second
    program compiled beside the first (XLA compiles with the GIL released)."""
    from concurrent.futures import ThreadPoolExecutor

    import jax

    from experiments.render import rollout_episodes
    from pghrl_jax import td3

    key = jax.random.PRNGKey(rng)
    one = jax.tree_util.tree_map(lambda x: x[setup.film_index], (setup.actor, setup.normalizer))
    films = []
    with ThreadPoolExecutor(max_workers=1) as pool:
        args = (setup.env, setup.policy, *one, key, num_episodes, list(film))
        filming = pool.submit(rollout_episodes, *args) if film else None
        res = td3.evaluate(
            setup.env,
            setup.actor,
            setup.normalizer,
            num_episodes=num_episodes,
            rng=key,
            config=setup.td3,
        )
        res = jax.device_get(res)
        if filming is not None:
            films = filming.result()
    outcomes = {
        k[: -len("/per_episode")]: np.asarray(v, float)
        for k, v in res.items()
        if k.endswith("/per_episode")
    }
    invalid = outcomes.pop("episode_invalid") > 0.5
    return Played(outcomes, invalid, films)


def play_mujoco(setup: Setup, num_episodes: int, rng: int, film: Sequence[int]) -> Played:
    """The same episodes with MuJoCo's C engine stepping the physics (host threads); the env's
    own code for actions, observations, rewards and success. No film: the renderer replays MJX."""
    import jax

    from pghrl_jax.td3.evaluate_engine import evaluate_with_physics

    res = evaluate_with_physics(
        setup.env,
        setup.actor,
        setup.normalizer,
        num_episodes=num_episodes,
        rng=jax.random.PRNGKey(rng),
        config=setup.td3,
        physics="mujoco",
        progress=True,
    )
    res = jax.device_get(res)
    outcomes = {
        k[: -len("/per_episode")]: np.asarray(v, float)
        for k, v in res.items()
        if k.endswith("/per_episode")
    }
    invalid = outcomes.pop("episode_invalid") > 0.5
    return Played(outcomes, invalid, [])


# One function per engine: (setup, episodes, rng, episodes to film) -> Played.
PHYSICS: dict[str, Callable[[Setup, int, int, Sequence[int]], Played]] = {
    "mjx": play_mjx,
    "mujoco": play_mujoco,
}


# ----------------------------------------------------------------- report and video


def size_table(played: Played, sides: tuple[float, ...], sizes: Sequence[float]) -> str:
    """Rates per size over every played seed's valid episodes (percent)."""
    side_of = played.outcomes["cube_side"]
    lines = [
        f"{'size':>6} {'side mm':>8} {'episodes':>9} {'invalid':>8} "
        + " ".join(f"{label:>10}" for _, label in TABLE_METRICS)
    ]
    by_side = {round(TRAINING_SIDE * (1 + s / 100), 6): s for s in sizes}
    for side in sorted(sides):
        mask = np.isclose(side_of, side, atol=1e-5)
        valid = mask & ~played.invalid
        cells = []
        for key, _ in TABLE_METRICS:
            v = played.outcomes[key][valid] if key in played.outcomes else np.array([])
            cells.append(f"{100 * v.mean():10.1f}" if v.size else f"{'-':>10}")
        lines.append(
            f"{size_label(by_side[side] / 100):>6} {1000 * side:8.2f} {int(mask.sum()):9d} "
            f"{int((mask & ~valid).sum()):8d} " + " ".join(cells)
        )
    return "\n".join(lines)


def _caption(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    ImageDraw.Draw(image).text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


def write_film(setup: Setup, played: Played, args: argparse.Namespace, renderer) -> str:
    from tqdm import tqdm

    from experiments.render import render_frames, write_video

    ctrl_dt = setup.env.config.ctrl_dt
    fps = 1.0 / ctrl_dt
    seed = setup.seed_labels[setup.film_index]
    frames = []
    with tqdm(total=sum(t.length + 1 for t in played.films), desc="rendering", unit="frame") as bar:
        for number, traj in zip(args.video_episodes, played.films):
            images = render_frames(renderer, traj, range(traj.length + 1), args.camera, bar)
            watchdog.beat()
            outcome = "success" if traj.final_success else "no success"
            for i, image in enumerate(images):
                end = f", {outcome}" if i == len(images) - 1 else ""
                side = f"{2000 * traj.half:.1f} mm"
                text = f"{seed} episode {number}, {side}, t={i * ctrl_dt:.2f} s{end}"
                frames.append(_caption(image, text))
            frames += [frames[-1]] * round(fps / 2)  # half a second on the outcome
    return write_video(frames, args.video, fps)


def run(args: argparse.Namespace, source: Source | None = None) -> int:
    source = resolve_source(args) if source is None else source
    return _run(source, args, check_scene(source))


def _run(source: Source, args: argparse.Namespace, scene: Path | None) -> int:
    from experiments.render import RenderUnavailable, open_renderer

    film = args.video_episodes if args.video is not None else ()  # checked in parse_args
    sides = sides_in_turn(args.sizes)
    setup = build(source, args, sides, scene)
    if args.video is None:
        return play(setup, source, args, sides, film, renderer=None)
    check_camera(setup.env.mj_model, args.camera)
    # Before the long part: a missing GL backend stops here.
    try:
        renderer = open_renderer(setup.env.mj_model, args.width, args.height, shadows=args.shadows)
    except RenderUnavailable as exc:
        raise PlayError(f"{exc}; set MUJOCO_GL=egl or osmesa, or leave out --video") from None
    try:
        return play(setup, source, args, sides, film, renderer)
    finally:
        renderer.close()


def play(setup: Setup, source: Source, args, sides, film, renderer) -> int:
    """Plays the episodes, prints the table and writes the video when ``renderer`` is given."""
    import jax

    platform = jax.devices()[0].platform
    print(
        f"{source.task}/{source.variant} from {source.policy_path}: "
        f"{', '.join(setup.seed_labels)}, {args.episodes} episodes per size, "
        f"{args.physics} on {platform}",
        flush=True,
    )
    t0 = time.time()
    with watchdog.phase(f"playing {len(sides) * args.episodes} episodes per seed", quiet=True):
        played = PHYSICS[args.physics](
            setup, num_episodes=len(sides) * args.episodes, rng=args.rng, film=film
        )
    print(f"episodes played in {time.time() - t0:.1f} s (compile included)")
    print(size_table(played, sides, args.sizes))
    for number, traj in zip(film, played.films):
        said = "success" if traj.final_success else "no success"
        evaluated = bool(played.outcomes["success"][setup.film_index, number] > 0.5)
        if evaluated != traj.final_success:  # the replay is a second program: say if it differs
            said += f" (in the evaluation: {'success' if evaluated else 'no success'})"
        print(f"filmed episode {number}: {said} after {traj.length} steps")
    if renderer is not None:
        t0 = time.time()
        with watchdog.phase("rendering", quiet=True):
            path = write_film(setup, played, args, renderer)
        print(f"wrote {path} in {time.time() - t0:.1f} s")
    return 0


def check_camera(mj_model, camera: str) -> None:
    """--camera names a camera of the scene (else the renderer fails after the episodes)."""
    import mujoco

    names = [
        mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(mj_model.ncam)
    ]
    if camera not in names:
        raise PlayError(f"--camera: unknown {camera!r}; the scene's cameras are {names}")


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parse_args(argv)
        source = resolve_source(args)  # every input file read and checked before any work
        with watchdog.Watchdog("experiments.play", args.stall_timeout):
            return run(args, source)
    except PlayError as exc:
        return validate.refuse(exc, argv)


if __name__ == "__main__":
    sys.exit(main())
