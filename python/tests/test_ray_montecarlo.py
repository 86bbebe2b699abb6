"""python -m feedlin.ray_montecarlo on a local Ray cluster (ray.init(num_cpus=2)): the merged campaign equals the single-process
`feedlin montecarlo` run file for file, byte for byte. Skipped where Ray is not installed, unless FEEDLIN_REQUIRE_RAY=1 (.ci/run sets
it after installing Ray), so CI cannot pass by skipping."""

import os
import subprocess
import sys

import pytest

if os.environ.get("FEEDLIN_REQUIRE_RAY") != "1":
    pytest.importorskip("ray")

# A small campaign: 40 tri-rotor Case 3 runs of 2 s with the spec's dispersions.
FLAGS = ["--case", "3", "--runs", "40", "--seed", "5", "--t-end", "2", "--tol", "0.5", "--worst", "3"]


def files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_ray_campaign_equals_the_single_process_campaign(feedlin_bin, tmp_path):
    single = tmp_path / "single"
    p = subprocess.run([str(feedlin_bin), "montecarlo", "trirotor", *FLAGS, "--out-dir", str(single)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    merged = tmp_path / "ray"
    env = dict(os.environ, FEEDLIN_BIN=str(feedlin_bin))
    env.pop("RAY_ADDRESS", None)
    p = subprocess.run(
        [sys.executable, "-m", "feedlin.ray_montecarlo", "trirotor", "--shards", "2", "--num-cpus", "2", *FLAGS, "--out-dir", str(merged)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    a, b = files(single), files(merged)
    assert sorted(a) == sorted(b)
    for name in a:
        assert a[name] == b[name], f"{name} differs between the Ray campaign and the single-process one"


def test_driver_refuses_a_shard_flag(feedlin_bin, tmp_path):
    env = dict(os.environ, FEEDLIN_BIN=str(feedlin_bin))
    p = subprocess.run(
        [sys.executable, "-m", "feedlin.ray_montecarlo", "trirotor", "--shards", "2", "--shard", "0/2", "--out-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert p.returncode == 2, p.stderr
