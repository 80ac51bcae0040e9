#!/usr/bin/env bash
# Are the lower bounds in pyproject.toml true? Install every dependency at exactly its floor in a
# throwaway venv, build the wheel with the build floor (setuptools warnings fail it), run the unit tests
# (not the integration, browser or network-namespace ones) and serve the page once (tests/floors/page_smoke.py).
# Not in CI: it downloads old releases. Usage: tests/floors/check_floors.sh [VENV]   (default /tmp/floors)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
venv=${1:-/tmp/floors}
py=${PYTHON:-python3.11}  # requires-python's floor
rm -rf "$venv"
"$py" -m venv "$venv"
# "name>=X[,<Y]" -> "name==X", for the runtime and the test dependencies
mapfile -t pins < <("$venv/bin/python" - "$root/pyproject.toml" <<'PY'
import re, sys, tomllib
p = tomllib.load(open(sys.argv[1], "rb"))["project"]
for spec in p["dependencies"] + p["optional-dependencies"]["test"]:
    m = re.match(r"\s*([A-Za-z0-9_.-]+)\s*>=\s*([0-9][0-9.]*)", spec)
    if not m:
        sys.exit(f"check_floors: {spec!r} has no lower bound")
    print(f"{m.group(1)}=={m.group(2)}")
PY
)
build=$(sed -n 's/^requires = \["setuptools>=\([0-9.]*\)"\]/\1/p' "$root/pyproject.toml")
echo "floors: ${pins[*]} setuptools==$build"
"$venv/bin/pip" install -q "${pins[@]}" "setuptools==$build" wheel
src=$(mktemp -d)
(cd "$root" && git ls-files -co --exclude-standard -z | xargs -0 tar -c) | tar -x -C "$src"
"$venv/bin/pip" wheel -v --no-deps --no-build-isolation -w "$src/dist" "$src" > "$src/build.log" 2>&1 || { tail -40 "$src/build.log"; exit 1; }
if grep -B2 -A8 "_Warning" "$src/build.log"; then echo "check_floors: the build warns (above)"; exit 1; fi
"$venv/bin/pip" install -q --no-deps --force-reinstall "$src"/dist/*.whl
cd "$root"
PYTHONPATH="$root" "$venv/bin/python" -m pytest -q -m "not integration" -p no:cacheprovider
PYTHONPATH="$root" "$venv/bin/python" tests/floors/page_smoke.py
echo "check_floors: every floor installs, builds and passes"
