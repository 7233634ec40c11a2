#!/usr/bin/env bash
# Creates (once) the Python environment the end-to-end tests use: the published `smc3` client
# from PyPI (the SMC3 tests) and vmp's own client library, `pip install ./clients/python` (the
# client tests), reinstalled whenever its sources change. Prints the interpreter's path.
# Idempotent; safe to run concurrently.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$here/../.."
venv="${VMP_PY_VENV:-$root/target/py-venv}"
mkdir -p "$(dirname "$venv")"
exec 9>"$venv.lock"
flock 9
if ! "$venv/bin/python" -c "import smc3" 2>/dev/null; then
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check "smc3==0.1.1" >&2
fi
client="$root/clients/python"
digest=$(cd "$client" && find . -name '*.py' -o -name '*.toml' | LC_ALL=C sort | xargs sha1sum | sha1sum | cut -c1-16)
if [ "$(cat "$venv/vmp-client.digest" 2>/dev/null)" != "$digest" ] \
    || ! "$venv/bin/python" -c "import vmp_client" 2>/dev/null; then
  "$venv/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps "$client" >&2
  echo "$digest" > "$venv/vmp-client.digest"
fi
echo "$venv/bin/python"
