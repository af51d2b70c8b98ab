#!/usr/bin/env bash
# Run every test: schema freshness, mypy, the C tests (normal and ASan+UBSan builds), a bounded
# libFuzzer run on the Zenoh receive path, and pytest (unit, cross-language and integration).
# With arguments, pytest runs once with them, serially (./test.sh -m qemu, ./test.sh tests/test_x.py).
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
if [ $# -gt 0 ]; then
  step "pytest $*"
  run python -m pytest -q -p no:cacheprovider "$@"
else
  # Two passes: everything that runs on the robot's clock (lockstep) or on none, in parallel
  # (pytest-xdist, one worker per CPU and one more, at most eight: much of a test is waiting on
  # other processes; idle workers take tests from busy ones, and a module's fixture is set up in
  # each worker that runs one of its tests); then the tests that must keep a wall-clock bound
  # (serial lines, QEMU, reconnect times), alone. Two workers per CPU were no faster on 2 cores
  # (167 s either way) and load the machine more than any user's run of one test does.
  jobs=$(( $(nproc) + 1 )); [ "$jobs" -gt 8 ] && jobs=8
  step "pytest: the suite, $jobs workers"
  run python -m pytest -q -p no:cacheprovider -n "$jobs" --dist worksteal -m "not realtime"
  step "pytest: the real-time tests, one at a time"
  run python -m pytest -q -p no:cacheprovider -m realtime
fi
echo
if [ $status -eq 0 ]; then echo "ALL TESTS PASSED"; else echo "SOME TESTS FAILED"; fi
exit $status
