"""The checks every command (sweep, play, compare, imitate) makes of its arguments and files before
any work: one rule per kind of option, so that the same option means the same in every command,
and one-line errors that name the option or file and what was expected (``BadInput``; the
commands print ``error: <message>`` and exit 2, or show the traceback with ``--debug``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import types
import typing
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

EXIT_BAD_INPUT = 2
# Upper bounds: beyond them a number is a typo, and it would fail late (or never end) otherwise.
MAX_COUNT = 2**31 - 1  # env steps and other counts: JAX counts them in int32
MAX_SEED = 2**31 - 1  # seed numbers and episode keys (jax.random.PRNGKey takes them)
MAX_SEEDS = 1024  # seeds trained or played together (each its own networks and buffer)
MAX_EPISODES = 100_000  # episodes per seed (and size): an evaluation runs them all at once
MAX_EPISODE_LENGTH = 100_000  # control steps
MAX_ENVS = 1_048_576  # envs stepped together per seed
MAX_PIXELS = 4096  # video width and height


class BadInput(ValueError):
    """A bad argument or input file: one line for the user, exit 2."""


# ----------------------------------------------------------------- the commands' plumbing


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: a BadInput, not usage text and SystemExit, so that a
    command's ``main`` returns 2 in-process too."""

    def error(self, message: str) -> typing.NoReturn:
        message = message.removeprefix("argument ")  # "argument --seeds: ..." -> "--seeds: ..."
        raise BadInput(f"{message} ({self.prog} --help lists the options)")


def prog(module: str) -> str:
    """How the user called the command: its console script (pghrl-sweep) or python -m."""
    called = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return called if called.startswith("pghrl-") else f"python -m {module}"


def add_debug(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of a bad-input error instead of one line",
    )


def refuse(exc: BaseException, argv: Sequence[str] | None = None) -> int:
    """Print ``exc`` as one error line and return the bad-input exit code; re-raise with --debug
    (looked up in ``argv`` itself: the error may come from parsing it)."""
    if "--debug" in (sys.argv[1:] if argv is None else list(argv)):
        raise exc
    print(f"error: {exc}", file=sys.stderr, flush=True)
    return EXIT_BAD_INPUT


# ----------------------------------------------------------------- numbers


def parse_int(text: str) -> int:
    """argparse type of every integer option: "2e7" reads as 20000000; "inf", "1.5", "x" do not."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not math.isfinite(value) or value != int(value):
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}")
    return int(text) if text.strip().lstrip("+-").isdigit() else int(value)  # exact for long digits


def parse_float(text: str) -> float:
    """argparse type of every real option: a finite number ("nan" and "inf" are typos here)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def path_arg(text: str) -> str:
    """argparse type of every path option: not empty (an empty path would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty one")
    return text


def path_type(text: str) -> Path:
    return Path(path_arg(text))


def _shown(value: Any) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) >= 1e12:
        return f"{value:.3g}"
    return repr(value) if isinstance(value, str) else str(value)


def integer(value: Any, option: str, lo: int, hi: int = MAX_COUNT, why: str = "") -> int:
    """``value`` as an int in [lo, hi]; BadInput naming ``option`` otherwise."""
    is_int = isinstance(value, int) and not isinstance(value, bool)
    if not is_int or value < lo:
        raise BadInput(f"{option} must be an integer >= {lo}{why}, got {_shown(value)}")
    if value > hi:
        raise BadInput(f"{option} must be an integer <= {hi:,}, got {_shown(value)}")
    return value


def count(value: Any, option: str, hi: int = MAX_COUNT) -> int:
    """Env steps, minibatches and other counts: >= 1."""
    return integer(value, option, 1, hi)


def interval(value: Any, option: str) -> int:
    """An env-step interval where 0 turns the thing off."""
    return integer(value, option, 0, MAX_COUNT, " (0: off)")


def seeds(value: Any, option: str = "--seeds") -> int:
    return integer(value, option, 1, MAX_SEEDS)


def seed(value: Any, option: str) -> int:
    """A seed number or an episode key (--first-seed, --demo-seed, --rng)."""
    return integer(value, option, 0, MAX_SEED)


def episodes(value: Any, option: str) -> int:
    return integer(value, option, 1, MAX_EPISODES)


def number(
    value: Any,
    option: str,
    *,
    above: float | None = None,
    at_least: float | None = None,
    why: str = "",
) -> float:
    """A finite real, > ``above`` or >= ``at_least`` where given."""
    real = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    bound = (
        f" > {above:g}"
        if above is not None
        else f" >= {at_least:g}"
        if at_least is not None
        else ""
    )
    if (
        not real
        or (above is not None and not value > above)
        or (at_least is not None and value < at_least)
    ):
        raise BadInput(f"{option} must be a finite number{bound}{why}, got {_shown(value)}")
    return float(value)


def positive(value: Any, option: str) -> float:
    """Learning rates and other scales: finite and > 0."""
    return number(value, option, above=0.0)


def seconds(value: Any, option: str, why: str = "") -> float:
    """A duration: finite and >= 0."""
    return number(value, option, at_least=0.0, why=why)


def choice(value: str, option: str, choices: Iterable[str]) -> str:
    choices = list(choices)
    if value not in choices:
        raise BadInput(f"{option}: unknown {value!r}; choose from {choices}")
    return value


def coordinator(text: str | None) -> None:
    """--coordinator: "auto" or HOST:PORT with a port in 1..65535 (checked before JAX waits on it)."""
    if text is None or text == "auto":
        return
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise BadInput(
            f"--coordinator must be HOST:PORT (a port in 1..65535) or auto, got {text!r}"
        )


# ----------------------------------------------------------------- config fields (--env, --td3)


def _matches(value: Any, hint: Any) -> bool:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return (
            isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        )
    if hint is str:
        return isinstance(value, str)
    if origin is tuple:
        if not isinstance(value, (tuple, list)):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_matches(v, args[0]) for v in value)
        return len(value) == len(args) and all(_matches(v, a) for v, a in zip(value, args))
    return True  # Any and the like: the config's own check decides


def _describe(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(_describe(args[0]))}"
        return f"a list of {len(args)} {_plural(_describe(args[0]))}"
    names = {
        bool: "true or false",
        int: "an integer",
        float: "a finite number",
        str: "a string",
        type(None): "null",
    }
    return names.get(hint, str(hint))


def config_fields(
    cls: type, pairs: Iterable[tuple[str, Any]], option: str, reserved: dict[str, str] | None = None
) -> None:
    """Every (FIELD, VALUE) of ``option`` names a field of dataclass ``cls`` (not one of
    ``reserved``: field -> what sets it instead) and has its type; BadInput naming the first that
    does not. Ranges are the config's own checks."""
    hints = typing.get_type_hints(cls)
    for name, value in pairs:
        if name in (reserved or {}):
            raise BadInput(f"{option} {name}: {reserved[name]}")
        if name not in hints:
            raise BadInput(
                f"{option} {name}: unknown field of {cls.__name__}; valid fields: {sorted(hints)}"
            )
        if not _matches(value, hints[name]):
            raise BadInput(
                f"{option} {name}={json.dumps(value, default=str)}: expected "
                f"{_describe(hints[name])}"
            )


def no_repeats(pairs: Iterable[tuple[str, Any]], option: str) -> None:
    seen = set()
    for name, _ in pairs:
        if name in seen:
            raise BadInput(f"{option} {name} is given twice: give each field once")
        seen.add(name)


# ----------------------------------------------------------------- input files


class Each:
    """A JSON object with any keys (non-empty unless ``empty``), each value of ``shape``."""

    def __init__(self, shape: Any, what: str = "entries", empty: bool = False):
        self.shape, self.what, self.empty = shape, what, empty


NUMBER = "number"  # int or float, not bool
SUCCESS = [(NUMBER, None)]  # a per-episode list: numbers, null for an invalid episode
PER_SEED = Each({"success": SUCCESS}, "seeds")  # seed -> per-episode outcomes
EVAL_JSON = Each(Each({"success": SUCCESS}, "cube sizes"), "seeds")  # seed -> size -> outcomes
DONE_JSON = {
    "env_steps?": int,
    "budget_env_steps?": int,
    "capped?": bool,
    "seeds?": [int],
    "scene_sha256?": (str, None),
    "learner?": str,
}
ENGINE_PAIRS = {"physics": {"mjx": PER_SEED, "mujoco": PER_SEED}}  # the same episodes in each
EVAL_MUJOCO_JSON = {**ENGINE_PAIRS, "heldout?": Each(ENGINE_PAIRS, "held-out physics", empty=True)}
EVAL_HELDOUT_JSON = Each(PER_SEED, "held-out physics", empty=True)
SCENE = {"sha256?": (str, None)}
SWEEP_CONFIG_JSON = {
    "sweep": {
        "tasks?": [str],
        "variants?": [str],
        "td3_overrides?": dict,
        "env_overrides?": dict,
        "learner?": str,
        "brax_overrides?": dict,
    },
    "scene?": SCENE,
    "env?": dict,
}
BC_JSON = {"scene_sha256": str, "config": {"seeds": int}, "td3_config": dict, "episode_length": int}


def _plural(kind: str) -> str:
    """ "a number or null" -> "numbers or nulls"."""
    return " or ".join(k.removeprefix("a ").removeprefix("an ") + "s" for k in kind.split(" or "))


def _kind(shape: Any) -> str:
    if isinstance(shape, tuple):
        return " or ".join(_kind(s) for s in shape)
    if isinstance(shape, (dict, Each)) or shape is dict:
        return "an object"
    if isinstance(shape, list):
        return f"a list of {_plural(_kind(shape[0]))}"
    return {
        NUMBER: "a number",
        None: "null",
        int: "an integer",
        bool: "true or false",
        str: "a string",
        list: "a list",
    }.get(shape, str(shape))


def _got(value: Any) -> str:
    return {
        dict: "an object",
        list: "a list",
        str: "a string",
        bool: "a bool",
        int: "an integer",
        float: "a number",
        type(None): "null",
    }.get(type(value), type(value).__name__)


def shape_error(value: Any, shape: Any, where: str = "") -> str | None:
    """Where ``value`` (parsed JSON) departs from ``shape``, in words; None when it fits. A shape
    is a type, NUMBER or None; a tuple of shapes (any one); [shape] (a list of them); {key: shape}
    (an object with those keys, "key?" optional, others allowed); or Each."""
    at = where or "the top level"
    if isinstance(shape, tuple):
        return (
            None
            if any(shape_error(value, s, where) is None for s in shape)
            else f"{at} must be {_kind(shape)}, got {_got(value)}"
        )
    if isinstance(shape, Each):
        if not isinstance(value, dict):
            return f"{at} must be an object, got {_got(value)}"
        if not value and not shape.empty:
            return f"{at} holds no {shape.what}"
        return next(
            (e for k, v in value.items() if (e := shape_error(v, shape.shape, f"{where}[{k!r}]"))),
            None,
        )
    if isinstance(shape, dict):
        if not isinstance(value, dict):
            return f"{at} must be an object, got {_got(value)}"
        for key, sub in shape.items():
            name = key.rstrip("?")
            if name not in value:
                if not key.endswith("?"):
                    return f"{at} has no {name!r}"
                continue
            if (e := shape_error(value[name], sub, f"{where}[{name!r}]")) is not None:
                return e
        return None
    if isinstance(shape, list):
        if not isinstance(value, list):
            return f"{at} must be {_kind(shape)}, got {_got(value)}"
        return next(
            (e for i, v in enumerate(value) if (e := shape_error(v, shape[0], f"{where}[{i}]"))),
            None,
        )
    if shape is None:
        ok = value is None
    elif shape == NUMBER:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    elif shape is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, shape)
    return None if ok else f"{at} must be {_kind(shape)}, got {_got(value)}"


def read_json(path: str | os.PathLike, shape: Any = None, expected: str = "") -> Any:
    """The JSON file at ``path``, checked against ``shape``; BadInput naming the file otherwise,
    and saying what it should be (``expected``, e.g. "a record of experiments.imitate")."""
    path = Path(path)
    if path.is_dir():
        raise BadInput(f"{path} is a folder, expected a JSON file")
    try:
        value = json.loads(path.read_text())
    except OSError as exc:
        raise BadInput(f"cannot read {path}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path} is not valid JSON ({exc})") from None
    if shape is not None and (problem := shape_error(value, shape)) is not None:
        raise BadInput(
            f"{path} is not {expected} ({problem})" if expected else f"{path}: {problem}"
        )
    return value


def policy_file(path: str | os.PathLike) -> int:
    """A policy file (``td3.checkpoint.save_policy``'s msgpack) read through and shape-checked:
    actors and normalisers with one leading seed axis; returns its seed count. Catches a truncated
    copy before a run starts from it (the networks' shapes are checked where it loads)."""
    import numpy as np
    from flax import serialization

    path = Path(path)
    if path.is_dir() or not path.exists():
        raise BadInput(f"{path}: no policy file there")
    try:
        tree = serialization.msgpack_restore(path.read_bytes())
    except OSError as exc:
        raise BadInput(f"cannot read {path}: {exc.strerror or exc}") from None
    except Exception as exc:  # msgpack raises several types for a truncated or foreign file
        raise BadInput(
            f"{path}: not a policy file, or a truncated one ({type(exc).__name__})"
        ) from None
    if not isinstance(tree, dict) or not {"actor", "normalizer"} <= set(tree):
        raise BadInput(f"{path}: not a policy file (no actor and normalizer)")
    leading = set()

    def walk(node):
        if isinstance(node, dict):
            for v in node.values():
                walk(v)
        else:
            a = np.asarray(node)
            leading.add(a.shape[0] if a.ndim else None)

    walk(tree)
    if len(leading) != 1 or None in leading:
        raise BadInput(f"{path}: not a policy file (its arrays have no common seed axis)")
    return leading.pop()


# ----------------------------------------------------------------- output paths


def _probe(path: Path, option: str, as_file: bool) -> None:
    """Create ``path`` (a folder, or a file with ``as_file``) inside a fresh temporary folder of its
    nearest existing ancestor, then remove it all: the real names are never touched, and a path a
    run could not write fails here (a read-only place, /proc, a file in the way, a bad name)."""
    target = Path(os.path.abspath(path))
    base = target.parent if as_file else target  # an existing file (--force) is probed by its name
    while not base.exists() and base.parent != base:
        base = base.parent
    if not base.is_dir():
        raise BadInput(f"{option}: cannot write {str(path)!r} ({base} is a file, not a folder)")
    try:
        probe = Path(tempfile.mkdtemp(prefix=".pghrl-write-check-", dir=base))
    except OSError as exc:
        raise BadInput(
            f"{option}: cannot write {str(path)!r} (nothing can be created in {base}: "
            f"{exc.strerror or exc})"
        ) from None
    try:
        rel = target.relative_to(base)
        inner = probe / rel
        if as_file:
            inner.parent.mkdir(parents=True, exist_ok=True)
            inner.open("x").close()
        elif str(rel) != ".":
            inner.mkdir(parents=True)
    except OSError as exc:
        raise BadInput(f"{option}: cannot write {str(path)!r} ({exc.strerror or exc})") from None
    finally:
        shutil.rmtree(probe, ignore_errors=True)


def _nonempty(path: str | os.PathLike | None, option: str) -> None:
    if path is None or str(path).strip() == "":
        raise BadInput(f"{option}: expected a path, got an empty one")


def writable_folder(path: str | os.PathLike, option: str) -> None:
    """An output folder (it may exist: the commands resume into theirs): non-empty, not a file,
    and a folder can be made (or written) there."""
    _nonempty(path, option)
    if Path(path).exists() and not Path(path).is_dir():
        raise BadInput(f"{option}: {str(path)!r} is a file, expected a folder")
    _probe(Path(path), option, as_file=False)


def same_path(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def output_file(
    path: str | os.PathLike,
    option: str,
    *,
    force: bool = False,
    inputs: Iterable[str | os.PathLike] = (),
    suffixes: Sequence[str] = (),
) -> None:
    """An output file: never one of ``inputs`` (even with --force), not an existing file unless
    ``force``, not a folder, ending in one of ``suffixes`` where given, and writable."""
    _nonempty(path, option)
    path = Path(path)
    for given in inputs:
        if same_path(path, given):
            raise BadInput(
                f"{option} {path} is one of this command's inputs: it would be overwritten;"
                " write elsewhere"
            )
    if suffixes and path.suffix.lower() not in suffixes:
        raise BadInput(f"{option} {path}: the file must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise BadInput(f"{option} {path} is a folder, expected a file name")
    if path.exists() and not force:
        raise BadInput(f"{option} {path} exists: pass --force to overwrite it, or write elsewhere")
    if path.exists() and not os.access(path, os.W_OK):
        raise BadInput(f"{option}: cannot write {str(path)!r} (the file is read-only)")
    _probe(path, option, as_file=True)
