#!/usr/bin/env sh
# Create the separate peers environment for bench/optimizers.py (mealpy and
# pyswarms pin an old numpy, so they stay out of the project's environment).
# Usage: sh bench/peers/setup.sh            -> <repo>/.venv-peers
#        PEERS_VENV=/some/dir sh bench/peers/setup.sh
set -e
here="$(cd "$(dirname "$0")/../.." && pwd)"
venv="${PEERS_VENV:-$here/.venv-peers}"
python3 -m venv "$venv"
"$venv/bin/pip" install mealpy pyswarms
"$venv/bin/python" -c "import mealpy, pyswarms; print('peers ready:', mealpy.__version__, pyswarms.__version__)"
