#!/usr/bin/env bash
# Install and open the operator console on the default HVU scenario (simulated fleet).
# Extra arguments go to `cbpa serve` (e.g. --scenario ctf, --port 8081).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec cbpa serve "$@"
