#!/bin/sh
# The fake cluster's job status (see submit.sh): running until the job's
# exit code is written, then success or failed.
set -eu
rc="${BLINDSPOTS_FAKE_CLUSTER:?}/$1.rc"
if [ ! -f "$rc" ]; then
    echo running
elif [ "$(cat "$rc")" = 0 ]; then
    echo success
else
    echo failed
fi
