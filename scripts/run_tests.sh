#!/usr/bin/env bash
# Run the test suite in an isolated ROS environment: its own ROS_DOMAIN_ID (reserved through
# domain_coordinator for the whole run), discovery on localhost only, logs in a temp folder.
# Leftover Fast DDS shared-memory segments of SIGKILLed test processes are cleaned afterwards.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${BEZIER_LEAP_VENV:-$ROOT/.venv}"
cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_LOG_DIR="$(mktemp -d -t bezier_leap_roslog.XXXXXX)"
export PYTHONDONTWRITEBYTECODE=1
export MPLBACKEND=Agg
# The domain is held for the run by a socket the python wrapper keeps open.
exec "$VENV/bin/python" - "$@" <<'PY'
import os, random, subprocess, sys
from domain_coordinator import domain_id

class _Selector:  # start at a random id: a stack run by hand on a low id is less likely hit
    def __init__(self):
        self.value = random.randrange(100)
    def __call__(self):
        self.value += 1
        return self.value % 100 + 1

with domain_id(_Selector()) as did:
    env = dict(os.environ, ROS_DOMAIN_ID=str(did))
    print(f"run_tests: ROS_DOMAIN_ID={did}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_LOG_DIR={env['ROS_LOG_DIR']}", flush=True)
    rc = subprocess.call([sys.executable, "-m", "pytest", *sys.argv[1:]], env=env)
    subprocess.call([os.path.join(os.path.dirname(sys.executable), "fastdds"), "shm", "clean"],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
sys.exit(rc)
PY
