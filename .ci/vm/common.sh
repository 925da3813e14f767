# Sourced by the scripts in .ci/vm/: where the VM lives and how the scripts talk.
# shellcheck shell=bash

vm_here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
vm_repo=$(cd "$vm_here/../.." && pwd)

# The cache of kernel, modules and initramfs. target/ is git-ignored and survives between runs.
VM_DIR=${FOOTFALL_VM_DIR:-$vm_repo/target/vm}

vm_log() { printf '%s: %s\n' "${0##*/}" "$*" >&2; }
vm_die() { vm_log "error: $*"; exit 1; }

# Seconds since the epoch with milliseconds, for timing without external tools.
vm_now() { local t=$EPOCHREALTIME; printf '%s' "${t%???}"; }
vm_elapsed() { awk -v a="$1" -v b="$(vm_now)" 'BEGIN { printf "%.2f", b - a }'; }

# The vcan tests are built for an explicit target so that crt-static reaches the test binaries
# (which then run in a guest without a C library) but not the build scripts and proc-macros.
vm_target=x86_64-unknown-linux-gnu

# cargo test for the VM: static binaries of $vm_target, run through run-vcan.sh.
#   vm_cargo_test -p PKG --features F --test T [--no-run] ...
# Line tables only: panics and backtraces keep file:line, while compiling, linking, the 9p reads
# of the binary and symbolising a backtrace under TCG all get cheaper than with full debuginfo.
vm_cargo_test() {
	CARGO_PROFILE_TEST_DEBUG=${CARGO_PROFILE_TEST_DEBUG:-line-tables-only} \
		RUSTFLAGS="${RUSTFLAGS:+$RUSTFLAGS }-C target-feature=+crt-static" \
		CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER="$vm_here/run-vcan.sh" \
		cargo test --locked --target "$vm_target" "$@"
}

# Reads cargo's --message-format=json on stdin; prints "TARGET-NAME<TAB>EXECUTABLE" per test binary.
vm_executables() {
	python3 -c '
import json, sys
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["profile"]["test"]:
        print(m["target"]["name"] + "\t" + m["executable"])
'
}
