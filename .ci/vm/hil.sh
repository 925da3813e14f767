#!/usr/bin/env bash
# The HIL stage of CI: every test target of the workspace gated on the feature `vcan` or
# `vcan_tests` (common.sh, vm_select), built and run where vcan0 and vcan1 exist: directly
# on a host whose kernel has vcan, else in a QEMU VM booted per test binary (this machine, CI).
#   bash .ci/vm/hil.sh
# Steps: VM setup (cached in target/vm/), one build of all vcan tests, selftest.sh (a failing guest
# test must fail the run), then cargo test of them all with run-vcan.sh as the runner; prints
# timings; fails if any test fails. A new vcan test needs only its [[test]] entry with
# required-features = ["vcan"]. FOOTFALL_HIL_LINK=static builds them static instead (common.sh).
set -euo pipefail
# shellcheck source=common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$vm_repo"

started=$(vm_now)
timings=()
phase() { timings+=("$(printf '%-34s %7s s' "$1" "$(vm_elapsed "$2")")"); }

mode=$("$vm_here/run-vcan.sh" --mode)
echo "hil: vcan tests run on the $mode"
if [ "$mode" = vm ]; then
	t=$(vm_now)
	vm=$("$vm_here/setup.sh")
	phase "VM setup" "$t"
	# The kernel the tests run on (pinned in setup.sh): its package and build.
	echo "hil: VM kernel $(sed -n 2p "$vm/kernel")"
fi

t=$(vm_now)
vm_select
phase "discover test targets" "$t"
echo "hil: test targets (package, feature, target):"
sed 's/^/  /' <<<"$vm_sel_list"

# One build of all of them (one feature set), then the self-test, then all of them in one cargo
# test with --no-fail-fast, so one failing binary does not hide the others.
t=$(vm_now)
vm_cargo_test "${vm_sel_base[@]}" "${vm_sel_tests[@]}" --no-run
# The programs a user starts (footfall-controller, footfall-sim), beside the test binaries, for
# tests/tests/hil_programs.rs.
vm_cargo_build_bins "${vm_sel_base[@]}"
phase "build (${FOOTFALL_HIL_LINK:-dynamic})" "$t"

t=$(vm_now)
"$vm_here/selftest.sh"
phase "selftest" "$t"

t=$(vm_now)
rc=0
vm_cargo_test "${vm_sel_base[@]}" "${vm_sel_tests[@]}" --no-fail-fast || rc=$?
phase "run $((${#vm_sel_tests[@]} / 2)) test binaries" "$t"

phase "HIL stage total" "$started"
echo
echo "hil: timing ($mode)"
printf '  %s\n' "${timings[@]}"
if [ "$rc" -ne 0 ]; then
	echo "hil: FAILED (cargo test exit $rc)"
	exit 1
fi
echo "hil: all vcan tests passed"
