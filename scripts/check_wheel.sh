#!/usr/bin/env bash
# The package stands alone: build the wheel, install it (with its dependencies,
# from the configured package index) into a fresh venv in a temporary directory
# away from the source tree, and run there what a new user runs first: the
# command line's help and version, a bad argument (exit status 2), the README
# example and `ffdem validate boussinesq --n 7`.
#
# Usage: bash scripts/check_wheel.sh      (PY=... picks the building Python;
#        default .venv/bin/python). About a minute, most of it pip install.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PY:-$ROOT/.venv/bin/python}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/ffdem-wheel.XXXXXX")
trap 'rm -rf "$WORK"' EXIT

echo "check_wheel: building the wheel"
# Build from a copy of the files git knows (tracked and not ignored), so that no
# build/ or egg-info lands in the checkout and no stale build/lib gets packaged.
mkdir "$WORK/src"
git -C "$ROOT" ls-files -z --cached --others --exclude-standard \
    | (cd "$ROOT" && tar --null --ignore-failed-read -T - -cf -) | tar -C "$WORK/src" -xf -
"$PY" -m pip wheel -q --no-deps --no-build-isolation -w "$WORK/dist" "$WORK/src" \
    2> >(grep -v -e "Warning" -e "warn(" >&2)
WHEEL=$(ls "$WORK"/dist/ffdem-*.whl)
# The experiments stay in the repository (experiments/README.md), out of the wheel.
"$PY" - "$WHEEL" <<'PYEOF'
import sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
stray = [n for n in names if n.startswith("experiments/") or "/experiments/" in n]
assert not stray, f"check_wheel: experiments in the wheel: {stray[:5]}"
assert "ffdem/benchmarks/bench_solvers.py" in names, "check_wheel: ffdem bench is missing"
PYEOF
# The README points at docs/: the source distribution must carry it.
(cd "$WORK/src" && "$PY" -c "from setuptools import build_meta as b; b.build_sdist('$WORK/sdist')") \
    > /dev/null 2>&1
tar tzf "$WORK"/sdist/ffdem-*.tar.gz > "$WORK/sdist.txt"  # (grep -q in a pipe trips pipefail)
grep -q "/docs/output.md$" "$WORK/sdist.txt" \
    || { echo "check_wheel: docs/ is missing from the sdist"; exit 1; }
echo "check_wheel: installing $(basename "$WHEEL") into a fresh venv"
"$PY" -m venv "$WORK/venv"
"$WORK/venv/bin/pip" install -q "$WHEEL[report]" 2> >(grep -v "is ignored: it is neither" >&2)

V="$WORK/venv/bin"
cd "$WORK"  # nowhere near the source tree
unset PYTHONPATH

# ffdem is the installed wheel (with py.typed), not the source tree.
"$V/python" - "$WORK" <<'PYEOF'
import pathlib, sys
import ffdem
where = pathlib.Path(ffdem.__file__).resolve()
assert str(where).startswith(sys.argv[1] + "/venv/"), where
assert (where.parent / "py.typed").is_file(), "py.typed is missing from the wheel"
print(f"check_wheel: ffdem {ffdem.__version__} from {where.parent}")
PYEOF

test "$("$V/ffdem" --version)" = "ffdem $("$V/python" -c 'import ffdem; print(ffdem.__version__)')"
"$V/ffdem" --help > /dev/null
"$V/ffdem" bench --help > /dev/null
"$V/ffdem" validate boussinesq --help > /dev/null
set +e
"$V/ffdem" validate boussinesq --ladder 7,x 2> bad.txt
rc=$?
set -e
if [ "$rc" -ne 2 ] || ! grep -q "is not a block count" bad.txt; then
    echo "check_wheel: a bad --ladder gave exit status $rc:"; cat bad.txt; exit 1
fi

echo "check_wheel: the README example"
"$V/python" - "$ROOT/README.md" <<'PYEOF'
import re, sys
text = open(sys.argv[1]).read()
example = text[text.index("## Example"):]
code = re.search(r"```python\n(.*?)```", example, re.S).group(1)
exec(compile(code, "README.md example", "exec"), {"__name__": "__main__"})
PYEOF
test -s column.vtu

echo "check_wheel: ffdem validate boussinesq --n 7"
"$V/ffdem" validate boussinesq --n 7 --out report > /dev/null
test -s report/report.md && test -s report/metrics.json
echo "check_wheel: OK"
