#!/usr/bin/env bash
# Proves the HIL chain can fail: a test that passes must give exit 0, and a test that fails, or a
# VM that dies, must give non-zero, both through run-vcan.sh and through cargo test. A chain that
# always said 0 would make every vcan test one that cannot fail.
#   bash .ci/vm/selftest.sh
set -euo pipefail
# shellcheck source=common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$vm_repo"

started=$(vm_now)
mode=$("$vm_here/run-vcan.sh" --mode)
log=$(mktemp "${TMPDIR:-/tmp}/footfall-selftest.XXXXXX")
trap 'rm -f "$log"' EXIT
failures=0
checks=0

# check NAME EXPECT CMD...: EXPECT is an exit status, or "nonzero". Also checks that the output
# has the line of grep pattern $want, when set, so a VM that ran nothing cannot pass.
want=
check() {
	local name=$1 expect=$2 rc t
	shift 2
	checks=$((checks + 1))
	t=$(vm_now)
	set +e
	"$@" >"$log" 2>&1
	rc=$?
	set -e
	local ok=1
	case "$expect" in
	nonzero) [ "$rc" -ne 0 ] || ok= ;;
	*) [ "$rc" -eq "$expect" ] || ok= ;;
	esac
	if [ -n "$ok" ] && [ -n "$want" ] && ! grep -qE "$want" "$log"; then ok=; fi
	if [ -n "$ok" ]; then
		printf 'selftest: ok    %-58s exit %3d (want %s) %6s s\n' "$name" "$rc" "$expect" "$(vm_elapsed "$t")"
	else
		printf 'selftest: WRONG %-58s exit %3d (want %s%s)\n' "$name" "$rc" "$expect" "${want:+, output /$want/}"
		sed 's/^/  | /' "$log"
		failures=$((failures + 1))
	fi
	want=
}

# The smoke test, built as hil.sh builds it (same features: no second build); its path from
# cargo's JSON messages.
vm_select
echo "selftest: building vm_smoke (${FOOTFALL_HIL_LINK:-dynamic})"
bin=$(vm_cargo_test "${vm_sel_base[@]}" --test vm_smoke --no-run --message-format=json |
	vm_executables | awk -F'\t' '$1 == "vm_smoke" { print $2 }' | tail -n 1)
[ -n "$bin" ] || vm_die "cargo built no vm_smoke executable"

want='^test result: ok\. 3 passed; 0 failed'
check "vm_smoke passes ($mode)" 0 "$vm_here/run-vcan.sh" "$bin"
want='^test frames_sent_on_vcan0_arrive_on_another_socket_unchanged_and_in_order \.\.\. FAILED'
check "vm_smoke with FOOTFALL_VM_SELFTEST_FAIL=1 fails ($mode)" nonzero \
	env FOOTFALL_VM_SELFTEST_FAIL=1 "$vm_here/run-vcan.sh" "$bin"
want='^test result: FAILED\.|error: test failed'
check "cargo test with FOOTFALL_VM_SELFTEST_FAIL=1 fails ($mode)" nonzero \
	env FOOTFALL_VM_SELFTEST_FAIL=1 bash -c '. "$1/common.sh" && vm_select && vm_cargo_test "${vm_sel_base[@]}" --test vm_smoke' _ "$vm_here"

if [ "$mode" = vm ]; then
	# busybox-static, a dependency of the VM anyway, is the one static program at hand.
	check "guest 'sh -c \"exit 7\"' gives 7" 7 "$vm_here/run-in-vm.sh" /bin/busybox sh -c 'exit 7'
	want='no exit status'
	check "guest that powers off before reporting gives 125" 125 "$vm_here/run-in-vm.sh" /bin/busybox poweroff -f
fi

echo "selftest: $checks checks, $failures wrong, $(vm_elapsed "$started") s"
[ "$failures" -eq 0 ]
