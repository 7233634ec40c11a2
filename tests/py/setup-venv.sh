#!/usr/bin/env bash
# Creates (once) the Python environment the SMC3 end-to-end tests use: the published `smc3`
# client from PyPI. Prints the interpreter's path. Idempotent; safe to run concurrently.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${VMP_PY_VENV:-$here/../../target/py-venv}"
mkdir -p "$(dirname "$venv")"
exec 9>"$venv.lock"
flock 9
if ! "$venv/bin/python" -c "import smc3" 2>/dev/null; then
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check "smc3==0.1.1" >&2
fi
echo "$venv/bin/python"
