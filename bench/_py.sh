# Sourced by the bench/ scripts: run Python from the project's virtual environment when present.
_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ -x "$_root/.venv/bin/python" ]; then PY="$_root/.venv/bin/python"; else PY="python3"; fi
export OMNIRT_BUILD="${OMNIRT_BUILD:-$_root/build}"
cd "$_root"
