"""The study as a Snakemake workflow (`blindspots snakefile`), run through
Snakemake's cluster-generic executor on a fake cluster
(tests/cluster/submit.sh and status.sh run each job as a local process):
the tables come out byte-identical to `blindspots run` on the same config,
the manifest calls every partition fresh, and a second Snakemake run has
nothing to do.
"""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("BLINDSPOTS_BIN", REPO / "target" / "debug" / "blindspots"))
CONFIG = REPO / "tests/fixtures/small.toml"
# A slice of the small study, 20 partitions: each cluster job starts a
# Snakemake process of its own (about a second), so the whole study would
# take minutes. The overrides reach every job through the Snakefile.
SETS = [
    "--set", 'domains=["catcher"]',
    "--set", 'oracle.oracles=["strict"]',
    "--set", 'collect.types=["R-AM","D-A"]',
    "--set", 'aggregate.methods=["ds"]',
]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


def blindspots(data, *args, check=True, sets=()):
    return subprocess.run(
        [str(BIN), "--config", str(CONFIG), "--data", str(data), *SETS, *sets, *args],
        check=check,
        capture_output=True,
        text=True,
    )


def tables(data):
    """Every file under `data` but the manifest, by relative path: its hash."""
    out = {}
    for p in sorted(data.rglob("*")):
        rel = p.relative_to(data)
        if p.is_file() and rel.parts[0] != "_manifest":
            out[str(rel)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def snakemake(work, snakefile, *args):
    env = dict(os.environ, BLINDSPOTS_FAKE_CLUSTER=str(work / "cluster"))
    (work / "cluster").mkdir(exist_ok=True)
    return subprocess.run(
        [
            str(SNAKEMAKE),
            "-s", str(snakefile),
            "--directory", str(work),
            "--executor", "cluster-generic",
            "--cluster-generic-submit-cmd", str(REPO / "tests/cluster/submit.sh"),
            "--cluster-generic-status-cmd", str(REPO / "tests/cluster/status.sh"),
            "--jobs", "4",
            "--cores", "2",
            "--latency-wait", "10",
            "--max-status-checks-per-second", "20",
            "--seconds-between-status-checks", "1",
            *args,
        ],
        env=env,
        capture_output=True,
        text=True,
    )


def test_snakemake_on_a_fake_cluster_gives_the_tables_of_a_local_run(tmp_path):
    local = tmp_path / "local"
    blindspots(local, "-q", "run")

    cluster = tmp_path / "cluster-data"
    snakefile = tmp_path / "Snakefile"
    blindspots(cluster, "snakefile", "--out", str(snakefile))
    text = snakefile.read_text()
    assert "rule fit:" in text and "rule all:" in text

    done = snakemake(tmp_path, snakefile)
    assert done.returncode == 0, done.stderr[-4000:]
    jobs = sorted((tmp_path / "cluster").glob("*.rc"))
    # One job per partition: every record the Snakefile lists.
    assert len(jobs) == text.count("/record.json\",\n") == 20, len(jobs)

    assert tables(cluster) == tables(local)
    status = blindspots(cluster, "status", check=False)
    assert status.returncode == 0, status.stdout + status.stderr

    again = snakemake(tmp_path, snakefile, "--dry-run")
    assert again.returncode == 0, again.stderr[-4000:]
    assert "Nothing to be done" in again.stdout + again.stderr


def test_fit_as_shards_gives_the_same_tables(tmp_path):
    """`[cluster] shards = { fit = 2 }`: each fit partition runs as two
    shard jobs and a merge; the tables are byte-identical to a local run,
    and the shards are gone once merged."""
    shards = ("--set", "cluster.shards={ fit = 2 }")
    local = tmp_path / "local"
    blindspots(local, "-q", "run")

    cluster = tmp_path / "cluster-data"
    snakefile = tmp_path / "Snakefile"
    blindspots(cluster, "snakefile", "--out", str(snakefile), sets=shards)
    text = snakefile.read_text()
    assert "rule fit_shard:" in text and "--merge 2" in text

    done = snakemake(tmp_path, snakefile)
    assert done.returncode == 0, done.stderr[-4000:]
    jobs = sorted((tmp_path / "cluster").glob("*.rc"))
    # 20 partitions, and two shard jobs for each of the 2 fit partitions.
    assert len(jobs) == 24, len(jobs)
    assert tables(cluster) == tables(local)
    assert not [p for p in (cluster / "_shards").rglob("*") if p.is_file()]
    status = blindspots(cluster, "status", check=False)
    assert status.returncode == 0, status.stdout + status.stderr
