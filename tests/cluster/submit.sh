#!/bin/sh
# A fake cluster for tests/python/test_cluster.py, behind Snakemake's
# cluster-generic executor: "submitting" runs the job script (the last
# argument) as a local background process and prints its job id; the exit
# code lands in $BLINDSPOTS_FAKE_CLUSTER/<id>.rc, which status.sh reads.
set -eu
state=${BLINDSPOTS_FAKE_CLUSTER:?set BLINDSPOTS_FAKE_CLUSTER to a folder}
for script; do :; done
id="job$$-$(date +%s%N)"
# BLINDSPOTS_FAKE_CLUSTER_NODES=1: each job starts in an empty folder of
# its own, as on a cluster without a shared filesystem.
if [ "${BLINDSPOTS_FAKE_CLUSTER_NODES:-}" = 1 ]; then
    script=$(realpath "$script")
    mkdir -p "$state/nodes/$id"
    cd "$state/nodes/$id"
fi
(
    set +e
    sh "$script" > "$state/$id.log" 2>&1
    echo $? > "$state/$id.rc.tmp"
    mv "$state/$id.rc.tmp" "$state/$id.rc"
) > /dev/null 2>&1 &
echo "$id"
