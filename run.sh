#!/usr/bin/env bash
# Set-up and entry point: `bash run.sh main` runs the main job (the paper reproduction, then
# benchmark v2 on the shipped policies and tuned rules, every track at the main size: 6 scenarios
# per track, no oracle; `bash run.sh main --quick` runs the benchmark's --quick variant instead; any
# other arguments go to `odv-ilc benchmark`), `bash run.sh test` the linters (ruff, mypy), the
# documentation build (mkdocs --strict) and the tests. The full protocol's benchmark
# (docs/benchmark/) is `odv-ilc benchmark --out docs/benchmark`.
# Either one creates the virtual environment (.venv, or $VENV) and installs the project into it
# the first time (torch==2.13.0 first: the CPU wheel where pip is configured for one, as on the
# project's machines; elsewhere set PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu, README).
set -euo pipefail
cd "$(dirname "$0")"
VENV="${VENV:-.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
# shellcheck disable=SC1091
. "$VENV/bin/activate"
stamp="$VENV/.installed-$(sha1sum pyproject.toml | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  python -m pip install --quiet --upgrade pip
  python -m pip install --quiet "torch==2.13.0"
  python -m pip install --quiet -e ".[dev,ray]"
  touch "$stamp"
fi
export MPLBACKEND=Agg
job="${1:-}"
[ $# -gt 0 ] && shift
case "$job" in
  main)
    odv-ilc reproduce --out results/reproduce
    if [ $# -eq 0 ]; then set -- --scenarios 6 --no-oracle; fi
    odv-ilc benchmark --out results/benchmark "$@"
    ;;
  test)
    # The linters and the documentation first (seconds), then the tests (minutes).
    ruff check
    mypy
    NO_MKDOCS_2_WARNING=1 mkdocs build --strict --quiet --site-dir "${TMPDIR:-/tmp}/odv-ilc-site"
    python -m pytest -q "$@"
    ;;
  *)
    echo "usage: bash run.sh main|test [extra arguments]" >&2
    exit 2
    ;;
esac
