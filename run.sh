#!/usr/bin/env bash
# laserbench: set everything up, then run the main job or the tests.
#
#   ./run.sh demo     set up, then `laserbench run` (the default suite -> results/)
#   ./run.sh test     set up (plus Chromium for the report's browser check), then the default
#                     test suite (pytest)
#   ./run.sh setup    set up only
#
# Set-up (idempotent): the LLVM >= 16 runtime Dr.Jit's CPU backend needs (Debian's libllvm19,
# installed with apt-get when running as root), a virtualenv in .venv with the package and its
# dev tools. Without root and without a suitable LLVM it stops with one line saying what to install.
set -euo pipefail
cd "$(dirname "$0")"

say() { printf 'laserbench setup: %s\n' "$*" >&2; }
die() { printf 'laserbench setup: error: %s\n' "$*" >&2; exit 1; }
is_root() { [ "$(id -u)" = 0 ]; }

apt_install() {
    is_root && command -v apt-get >/dev/null || return 1
    if [ -z "${_APT_UPDATED:-}" ]; then
        DEBIAN_FRONTEND=noninteractive apt-get update -qq >&2 || return 1
        _APT_UPDATED=1
    fi
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >&2
}

find_python() {
    for py in "${PYTHON:-}" python3.11 python3.12 python3.13 python3; do
        [ -n "$py" ] && command -v "$py" >/dev/null || continue
        if "$py" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
            echo "$py"; return 0
        fi
    done
    return 1
}

have_llvm16() {
    # Dr.Jit loads libLLVM by itself; it needs major version >= 16.
    [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -f "$DRJIT_LIBLLVM_PATH" ] && return 0
    ldconfig -p 2>/dev/null | grep -Eq 'libLLVM(-(1[6-9]|[2-9][0-9])|\.so\.(1[6-9]|[2-9][0-9]))'
}

setup() {
    have_llvm16 || {
        is_root && say "installing the LLVM 19 runtime for Dr.Jit (libllvm19)"
        apt_install libllvm19 || die "Dr.Jit needs libLLVM >= 16: run 'sudo apt-get install -y libllvm19' (or set DRJIT_LIBLLVM_PATH)"
        have_llvm16 || die "libllvm19 installed but not found by ldconfig; set DRJIT_LIBLLVM_PATH to libLLVM-19.so"
    }
    py=$(find_python) || {
        apt_install python3 python3-venv || die "Python >= 3.11 is needed: run 'sudo apt-get install -y python3 python3-venv'"
        py=$(find_python) || die "Python >= 3.11 is needed"
    }
    if [ ! -x .venv/bin/python ]; then
        say "creating .venv with $py"
        # --copies: the venv's interpreter is its own file, so tools can tell it from the system one.
        "$py" -m venv --copies .venv 2>/dev/null || {
            rm -rf .venv
            apt_install python3-venv || die "the venv module is missing: run 'sudo apt-get install -y python3-venv'"
            "$py" -m venv --copies .venv
        }
    fi
    stamp=.venv/.laserbench-installed
    want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
    if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
        say "installing laserbench and its dependencies into .venv"
        .venv/bin/python -m pip install -q --upgrade pip >&2
        .venv/bin/python -m pip install -q -e '.[dev]' >&2
        # numba compiles each kernel once per machine and caches it beside the source: do it here,
        # not in the first scan or test run (~35 s on 2 cores).
        .venv/bin/python -m bench.harness.warm_kernels >&2
        echo "$want" > "$stamp"
    fi
}

# Bytecode caches let each Python process start faster (the tests start many); an environment that
# turns them off would make every process compile the whole package again.
unset PYTHONDONTWRITEBYTECODE

cmd=${1:-demo}
shift || true
case "$cmd" in
    setup) setup ;;
    demo) setup; exec .venv/bin/laserbench run --out results "$@" ;;
    test)
        setup
        # The report's browser check needs a real headless Chromium (Debian's package).
        command -v chromium >/dev/null || apt_install chromium ||
            say "chromium not installed: the report's browser check will be skipped"
        # The 15 slowest tests are printed so a slow one is seen. With 2+ cores the suite runs on
        # pytest-xdist workers, each rendering with its share of the cores (tests/conftest.py).
        parallel=()
        # worksteal: an idle worker takes tests queued on the other (the long ones come in bursts).
        [ "$(nproc 2>/dev/null || echo 1)" -ge 2 ] && parallel=(-n auto --dist worksteal)
        exec .venv/bin/python -m pytest --durations=15 "${parallel[@]}" "$@" ;;
    *) die "unknown command '$cmd' (use: demo, test, setup)" ;;
esac
