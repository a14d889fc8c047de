#!/usr/bin/env bash
# Create the project's venv (make setup): from the distribution's python3 when it is the same
# Python version as the python3 on PATH and can make a venv, else from the python3 on PATH.
#
# Why: Debian and Ubuntu build their python3 with profile-guided optimization and LTO; an
# interpreter built by pyenv with its default flags (the python3 on this machine's PATH) is not.
# Every node, the offline simulator and the tests are pure-Python loops around compiled
# libraries, so the interpreter's build shows in every figure: one offline 15 s run at 478-480x
# real time under Debian's 3.11.2 against 420-424x under pyenv's 3.11.7, same packages, same
# machine (docs/simulation.md, "Speed"). Override with BASE_PYTHON=/path/to/python3.
#
#   tools/make_venv.sh VENV           create VENV
#   tools/make_venv.sh --check VENV   say so when an existing VENV was made from another
#                                     interpreter than the one VENV would be made from now
set -euo pipefail
check=0
if [[ "${1:-}" == "--check" ]]; then
    check=1
    shift
fi
venv="${1:?usage: tools/make_venv.sh [--check] VENV_DIR}"
path_py="$(command -v python3 || true)"
version() { "$1" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null; }

dist=/usr/bin/python3
pick="${BASE_PYTHON:-$path_py}"
# the distribution's, unless BASE_PYTHON says otherwise: when it is the same version as python3
# on PATH (the pinned wheels are built for it) and can make a venv (Debian: python3-venv)
if [[ -z "${BASE_PYTHON:-}" && -x "$dist" && "$dist" != "$path_py" ]] &&
    [[ -z "$path_py" || "$(version "$dist")" == "$(version "$path_py")" ]] &&
    "$dist" -c 'import ensurepip, venv' 2>/dev/null; then
    pick="$dist"
fi
if [[ -z "$pick" ]]; then
    echo "tools/make_venv.sh: no python3 found (set BASE_PYTHON=/path/to/python3)" >&2
    exit 1
fi
# the interpreter a venv was made from (itself for a plain interpreter); "" when it cannot say
base_of() {
    "$1" -c 'import os, sys; print(os.path.realpath(sys._base_executable))' 2>/dev/null || true
}
if (( check )); then
    [[ -x "$venv/bin/python" ]] || exit 0
    have="$(base_of "$venv/bin/python")" want="$(base_of "$pick")"
    if [[ -n "$have" && -n "$want" && "$have" != "$want" ]]; then
        echo "note: $venv was made from $have; a new one would be made from $want" \
            "(tools/make_venv.sh says why); rm -rf $venv && make setup to switch"
    fi
    exit 0
fi
if ! "$pick" -c 'import ensurepip, venv' 2>/dev/null; then
    echo "tools/make_venv.sh: $pick cannot make a venv (no ensurepip): on Debian/Ubuntu" \
        "install python3-venv (apt install python3-venv), or set BASE_PYTHON=/path/to/python3" >&2
    exit 1
fi
echo "creating $venv from $pick (Python $(version "$pick"))"
"$pick" -m venv "$venv"
