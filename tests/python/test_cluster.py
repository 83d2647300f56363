"""The study as a Snakemake workflow (`blindspots snakefile`), run through
Snakemake's cluster-generic executor on a fake cluster
(tests/cluster/submit.sh and status.sh run each job as a local process):
the tables come out byte-identical to `blindspots run` on the same config,
the manifest calls every partition fresh, and a second Snakemake run has
nothing to do; and through a local S3 server (moto) with no shared
filesystem, each job in a folder of its own.
"""

import contextlib
import hashlib
import os
import socket
import subprocess
import sys
import time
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


def ours(rel):
    """Whether a data folder's file is blindspots' (not the manifest, not the
    marker Snakemake keeps in a directory output, the report's folder)."""
    rel = Path(rel)
    return rel.parts[0] != "_manifest" and rel.name != ".snakemake_timestamp"


def tables(data):
    """Every file under `data` but the manifest, by relative path: its hash."""
    out = {}
    for p in sorted(data.rglob("*")):
        rel = p.relative_to(data)
        if p.is_file() and ours(rel):
            out[str(rel)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# Snakemake's cluster-generic executor, submitting to the fake cluster.
FAKE_CLUSTER = [
    "--executor", "cluster-generic",
    "--cluster-generic-submit-cmd", str(REPO / "tests/cluster/submit.sh"),
    "--cluster-generic-status-cmd", str(REPO / "tests/cluster/status.sh"),
    "--jobs", "4",
    "--cores", "2",
    "--latency-wait", "10",
    "--max-status-checks-per-second", "20",
    "--seconds-between-status-checks", "1",
]


def failed_jobs(cluster):
    """The logs of the fake cluster's failed jobs, for an assertion's message."""
    return "".join(
        rc.with_suffix(".log").read_text()[-3000:]
        for rc in sorted(cluster.glob("*.rc"))
        if rc.read_text().strip() != "0"
    )


def snakemake(work, snakefile, *args):
    env = dict(os.environ, BLINDSPOTS_FAKE_CLUSTER=str(work / "cluster"))
    (work / "cluster").mkdir(exist_ok=True)
    return subprocess.run(
        [str(SNAKEMAKE), "-s", str(snakefile), "--directory", str(work), *FAKE_CLUSTER, *args],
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
    assert done.returncode == 0, done.stderr[-4000:] + failed_jobs(tmp_path / "cluster")
    jobs = sorted((tmp_path / "cluster").glob("*.rc"))
    # One job per partition: every record the Snakefile lists.
    assert len(jobs) == text.count("/record.json\",\n") == 20, len(jobs)

    assert tables(cluster) == tables(local)
    status = blindspots(cluster, "status", check=False)
    assert status.returncode == 0, status.stdout + status.stderr

    again = snakemake(tmp_path, snakefile, "--dry-run")
    assert again.returncode == 0, again.stderr[-4000:]
    assert "Nothing to be done" in again.stdout + again.stderr

    # A changed setting: the regenerated Snakefile's params make Snakemake
    # rerun the two calibrate jobs, then what reads them (two evaluate
    # jobs and the report), and nothing else; the manifest agrees.
    nearest = ("--set", "model.calibration=nearest")
    blindspots(cluster, "snakefile", "--out", str(snakefile), sets=nearest)
    done = snakemake(tmp_path, snakefile)
    assert done.returncode == 0, done.stderr[-4000:] + failed_jobs(tmp_path / "cluster")
    assert len(list((tmp_path / "cluster").glob("*.rc"))) == 20 + 5
    status = blindspots(cluster, "status", check=False, sets=nearest)
    assert status.returncode == 0, status.stdout + status.stderr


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
    assert done.returncode == 0, done.stderr[-4000:] + failed_jobs(tmp_path / "cluster")
    jobs = sorted((tmp_path / "cluster").glob("*.rc"))
    # 20 partitions, and two shard jobs for each of the 2 fit partitions.
    assert len(jobs) == 24, len(jobs)
    assert tables(cluster) == tables(local)
    assert not [p for p in (cluster / "_shards").rglob("*") if p.is_file()]
    status = blindspots(cluster, "status", check=False)
    assert status.returncode == 0, status.stdout + status.stderr


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def s3_server():
    """A local S3 server (moto) on the loopback, for as long as the block runs."""
    port = free_port()
    server = subprocess.Popen(
        [str(Path(sys.executable).parent / "moto_server"), "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.05)
        else:
            raise RuntimeError("moto_server did not start")
        yield url
    finally:
        server.terminate()
        server.wait()


def test_snakemake_through_s3_without_a_shared_filesystem(tmp_path):
    """`snakefile --storage` with `--shared-fs-usage none` (and fit as shards):
    every job starts in an empty folder of its own (the fake cluster's nodes),
    downloads the tables it reads from S3 and uploads what it writes; the
    tables in the bucket are byte-identical to `blindspots run`'s, no shard is
    left there, and nothing lands in a shared data folder."""
    import boto3

    local = tmp_path / "local"
    blindspots(local, "-q", "run")

    work = tmp_path / "submit"
    work.mkdir()
    # With fit as shards too: the shard jobs' tables travel through the
    # bucket to the merge job.
    shards = ["--set", "cluster.shards={ fit = 2 }"]
    made = subprocess.run(
        [str(BIN), "--config", str(CONFIG), "--data", "data", *SETS, *shards, "snakefile", "--storage", "--out", "Snakefile"],
        cwd=work,
        capture_output=True,
        text=True,
    )
    assert made.returncode == 0, made.stderr
    # An absolute data folder names no objects: refused, clearly.
    refused = blindspots(tmp_path / "abs", "snakefile", "--storage", check=False)
    assert refused.returncode != 0 and "relative" in refused.stderr, refused.stderr

    key = ["--storage-s3-access-key", "testing", "--storage-s3-secret-key", "testing"]
    with s3_server() as url:
        s3 = boto3.client(
            "s3",
            endpoint_url=url,
            aws_access_key_id="testing",
            aws_secret_access_key="testing",
            region_name="us-east-1",
        )
        s3.create_bucket(Bucket="blindspots")
        env = dict(
            os.environ,
            BLINDSPOTS_FAKE_CLUSTER=str(tmp_path / "cluster"),
            BLINDSPOTS_FAKE_CLUSTER_NODES="1",
            # The jobs call `python -m snakemake`: this environment's.
            PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        )
        (tmp_path / "cluster").mkdir()
        done = subprocess.run(
            [
                str(SNAKEMAKE),
                "-s", "Snakefile",
                *FAKE_CLUSTER,
                "--default-storage-provider", "s3",
                "--default-storage-prefix", "s3://blindspots/study",
                "--shared-fs-usage", "none",
                "--job-deploy-sources",
                "--storage-s3-endpoint-url", url,
                *key,
            ],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
        )
        assert done.returncode == 0, done.stderr[-4000:] + failed_jobs(tmp_path / "cluster")
        # 20 partitions and two shard jobs for each of the 2 fit partitions.
        nodes = list((tmp_path / "cluster" / "nodes").iterdir())
        assert len(nodes) == 24, len(nodes)

        stored = {}
        for page in s3.get_paginator("list_objects_v2").paginate(Bucket="blindspots", Prefix="study/data/"):
            for o in page.get("Contents", []):
                rel = o["Key"].removeprefix("study/data/")
                if ours(rel):
                    body = s3.get_object(Bucket="blindspots", Key=o["Key"])["Body"].read()
                    stored[rel] = hashlib.sha256(body).hexdigest()
        left = s3.list_objects_v2(Bucket="blindspots", Prefix="study/data/_shards/").get("KeyCount", 0)
    assert stored == tables(local)
    assert left == 0, left
    # The submitting host holds no tables: they live in the bucket only.
    assert not (work / "data").exists()
