"""What each device call sends, against the device tool's 64 MiB limit: tracked and
untracked-not-ignored files plus the carried wheels (.whl/). Committed results (policy files are
3.9 MB a cell) fill it fast; an oversized call is refused, so check before spending device time.

    python benchmarks/gpu/tree_size.py [--carry .whl]    # exit 2 if over the limit
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

LIMIT_BYTES = 64 * 2**20


def tree_bytes(root: str = ".") -> int:
    """Bytes of the files git would send: tracked (as on disk now) and untracked-not-ignored."""
    listed = subprocess.run(["git", "-C", root, "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            capture_output=True, check=True).stdout.decode()
    paths = {os.path.join(root, p) for p in listed.split("\0") if p}
    return sum(os.lstat(p).st_size for p in paths if os.path.lexists(p))  # links travel as links


def folder_bytes(path: str) -> int:
    if os.path.isfile(path):
        return os.path.getsize(path)
    return sum(os.lstat(os.path.join(d, f)).st_size for d, _, files in os.walk(path) for f in files)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--carry", action="append", default=None, help="carried path (default: .whl)")
    parser.add_argument("--root", default=".")
    args = parser.parse_args(argv)
    carry = args.carry or [".whl"]
    tree = tree_bytes(args.root)
    carried = {c: folder_bytes(os.path.join(args.root, c)) for c in carry if os.path.exists(os.path.join(args.root, c))}
    total = tree + sum(carried.values())
    mib = lambda b: f"{b / 2**20:.1f} MiB"  # noqa: E731
    parts = ", ".join(f"{c} {mib(b)}" for c, b in carried.items())
    print(f"device tree: files {mib(tree)}" + (f" + {parts}" if parts else "")
          + f" = {mib(total)} of {mib(LIMIT_BYTES)} ({mib(LIMIT_BYTES - total)} left)")
    if total > LIMIT_BYTES:
        print("over the device tool's limit: ignore or drop files (e.g. policy files a later run does not need) first")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
