"""A Monte Carlo campaign of ``feedlin montecarlo`` on a Ray cluster: each shard is one Ray task, the shards' files come back to the
driver, and ``feedlin montecarlo-merge`` writes the files one unsharded run writes (byte for byte).

    python -m feedlin.ray_montecarlo MODEL --shards N --out-dir DIR [--address ADDR] [--num-cpus C] [--threads T] MONTECARLO_FLAGS...

Every flag this module does not know is passed to ``feedlin montecarlo`` unchanged (``--case 3 --runs 10000 --seed 1 --integral``
...). Each task runs ``feedlin montecarlo MODEL FLAGS --shard I/N --threads T --out-dir TMP`` on a worker (one CPU per task and
``--threads 1`` by default, so Ray's scheduler decides the parallelism) and returns the shard's ``summary.json`` and ``runs.csv``;
the shards are written into a scratch folder (or ``--keep-shards FOLDER``) and merged into ``DIR``, which then holds exactly the files
of one unsharded run. The scheduling is Ray's; nothing here schedules.

The binary: ``FEEDLIN_BIN`` if set, else ``feedlin`` on the PATH. On a multi-node cluster it must exist at that path on every node
(a shared file system, or the same install everywhere). ``--address`` (or ``RAY_ADDRESS``) joins a running cluster; without it
``ray.init`` starts a local one with ``--num-cpus`` CPUs.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

# The files of a shard that the merge reads.
SHARD_FILES = ("summary.json", "runs.csv")


def feedlin_binary() -> str:
    """The feedlin binary: FEEDLIN_BIN, else `feedlin` on the PATH."""
    env = os.environ.get("FEEDLIN_BIN")
    if env:
        return env
    found = shutil.which("feedlin")
    if found:
        return found
    raise SystemExit("feedlin.ray_montecarlo: no feedlin binary: set FEEDLIN_BIN or put `feedlin` on the PATH")


def run_shard(binary: str, model: str, flags: list[str], index: int, count: int, threads: int) -> dict[str, bytes]:
    """Runs shard `index` of `count` in a scratch folder and returns its files (name -> bytes)."""
    with tempfile.TemporaryDirectory(prefix=f"feedlin-shard{index}-") as tmp:
        cmd = [binary, "montecarlo", model, *flags, "--shard", f"{index}/{count}", "--threads", str(threads), "--out-dir", tmp]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"shard {index}/{count}: `{' '.join(cmd)}` exited {p.returncode}:\n{p.stderr}")
        return {name: (Path(tmp) / name).read_bytes() for name in SHARD_FILES}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m feedlin.ray_montecarlo",
        description="Run the shards of a `feedlin montecarlo` campaign as Ray tasks and merge them (unknown flags go to `feedlin montecarlo`).",
    )
    ap.add_argument("model", help="model name (see `feedlin models`)")
    ap.add_argument("--shards", type=int, required=True, help="number of shards (Ray tasks)")
    ap.add_argument("--out-dir", required=True, help="folder of the merged campaign")
    ap.add_argument("--keep-shards", default=None, help="keep the shards' files in this folder (default: a scratch folder, removed)")
    ap.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else a local cluster)")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local cluster (ignored with --address)")
    ap.add_argument("--threads", type=int, default=1, help="--threads of each shard's feedlin process (default 1: one CPU per task)")
    args, flags = ap.parse_known_args(argv)
    if args.shards < 1:
        ap.error("--shards must be at least 1")
    if any(f == "--shard" or f.startswith("--shard=") for f in flags):
        ap.error("--shard is set per task; give --shards N")

    import ray  # imported here so `--help` works without Ray

    binary = feedlin_binary()
    address = args.address or os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address)
    else:
        ray.init(num_cpus=args.num_cpus)
    try:
        task = ray.remote(num_cpus=args.threads)(run_shard)
        futures = [task.remote(binary, args.model, flags, i, args.shards, args.threads) for i in range(args.shards)]
        results = ray.get(futures)
    finally:
        ray.shutdown()

    with tempfile.TemporaryDirectory(prefix="feedlin-shards-") as scratch:
        root = Path(args.keep_shards) if args.keep_shards else Path(scratch)
        shard_dirs = []
        for i, files in enumerate(results):
            d = root / f"shard-{i:04d}-of-{args.shards:04d}"
            d.mkdir(parents=True, exist_ok=True)
            for name, data in files.items():
                (d / name).write_bytes(data)
            shard_dirs.append(str(d))
        p = subprocess.run([binary, "montecarlo-merge", *shard_dirs, "--out-dir", args.out_dir], capture_output=True, text=True)
    sys.stderr.write(p.stderr)
    if p.returncode != 0:
        return p.returncode
    sys.stdout.write(p.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
