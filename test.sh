#!/usr/bin/env bash
# Run every test: schema freshness, mypy, the C tests (normal and ASan+UBSan builds), a bounded
# libFuzzer run on the Zenoh receive path, and pytest (unit, cross-language and integration).
set -uo pipefail
cd "$(dirname "$0")"
export PATH="$PWD/.venv/bin:$PATH"
export OMNIRT_BUILD="$PWD/build"
status=0
step() { echo; echo "=== $*"; }
run() { "$@" || { echo "FAILED: $*"; status=1; }; }

step "generated codecs are fresh"
run python schemas/gen.py --check
step "mypy --strict"
run python -m mypy
step "C build and tests"
run cmake -S slave_c -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DPython3_EXECUTABLE="$PWD/.venv/bin/python" >/dev/null
run cmake --build build
run ctest --test-dir build --output-on-failure
step "C tests under AddressSanitizer + UndefinedBehaviorSanitizer"
run cmake -S slave_c -B build-asan -G Ninja -DOM_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug -DPython3_EXECUTABLE="$PWD/.venv/bin/python" >/dev/null
run cmake --build build-asan
run ctest --test-dir build-asan --output-on-failure
if [ -x slave_c/fuzz/run-fuzz ]; then
  step "libFuzzer on the Zenoh receive path (${OMNIRT_FUZZ_SECONDS:-30} s)"
  run slave_c/fuzz/run-fuzz "${OMNIRT_FUZZ_SECONDS:-30}"
fi
step "pytest"
run python -m pytest -q -p no:cacheprovider "$@"
echo
if [ $status -eq 0 ]; then echo "ALL TESTS PASSED"; else echo "SOME TESTS FAILED"; fi
exit $status
