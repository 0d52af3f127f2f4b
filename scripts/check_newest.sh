#!/usr/bin/env bash
# ruff and mypy of the project on the newest releases its pyproject.toml admits (not the lock),
# in a throw-away venv. Reports what they say; exits 0 whatever they find, since the locked
# toolchain is what CI runs. Usage: scripts/check_newest.sh [UV]
set -uo pipefail
cd "$(dirname "$0")/.."
uv="${1:-uv}"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
python3 -m venv "$dir/venv"
if ! "$uv" pip install --quiet --python "$dir/venv/bin/python" --upgrade -e '.[dev]'; then
    echo "newest: could not install the newest releases (see above)"
    exit 0
fi
"$uv" pip freeze --python "$dir/venv/bin/python" \
    | grep -Ei '^(numpy|scipy|mypy|ruff|optuna|pandas|cvxpy|control|numba)==' | tr '\n' ' '
echo
status=0
"$dir/venv/bin/ruff" check halfcar_tune tests scripts bench || status=1
"$dir/venv/bin/mypy" --cache-dir "$dir/mypy-cache" halfcar_tune || status=1
if [ "$status" -eq 0 ]; then
    echo "newest: ruff and mypy clean on the newest releases"
else
    echo "newest: ruff or mypy report problems on the newest releases (the locked path is unaffected)"
fi
exit 0
