#!/usr/bin/env sh
# Create the kinematics peers environment for bench/kinematics_urdf_peers.py and
# tests/kinematics/test_urdf.py (pinocchio + the URDFs example-robot-data ships;
# kept out of the project's environment, as they bring their own numpy and C++ libraries).
# Usage: sh bench/peers/setup_kin.sh            -> <repo>/.venv-kin-peers
#        KIN_PEERS_VENV=/some/dir sh bench/peers/setup_kin.sh
set -e
here="$(cd "$(dirname "$0")/../.." && pwd)"
venv="${KIN_PEERS_VENV:-$here/.venv-kin-peers}"
python3 -m venv "$venv"
"$venv/bin/pip" install pin example-robot-data
echo '{"action": "locate"}' | "$venv/bin/python" "$here/bench/peers/urdf_fk_peer.py"
echo
echo "kinematics peers ready: $venv"
