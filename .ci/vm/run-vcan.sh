#!/usr/bin/env bash
# Runs a program where the SocketCAN interfaces vcan0 and vcan1 exist: directly when this host's
# kernel has vcan, else inside the HIL VM (run-in-vm.sh). Exits with the program's exit status.
# The cargo runner of the vcan tests:
#   CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER=$PWD/.ci/vm/run-vcan.sh \
#   RUSTFLAGS='-C target-feature=+crt-static' \
#   cargo test -p footfall-tests --features vcan --target x86_64-unknown-linux-gnu
# Usage: run-vcan.sh BINARY [ARGS...] | run-vcan.sh --mode (prints host or vm)
# FOOTFALL_HIL_MODE=host|vm forces the choice (default auto). (FOOTFALL_VCAN is the hal test's interface name.)
set -euo pipefail
# shellcheck source=common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"

is_vcan() { [ "$(cat "/sys/class/net/$1/type" 2>/dev/null)" = 280 ]; } # ARPHRD_CAN

host_has_vcan() {
	is_vcan vcan0 && is_vcan vcan1 && return 0
	# Can this kernel make a vcan interface (module present, and we may)? Try and undo.
	if ip link add dev vcan-probe type vcan 2>/dev/null; then
		ip link del dev vcan-probe
		return 0
	fi
	return 1
}

mode=${FOOTFALL_HIL_MODE:-auto}
if [ "$mode" = auto ]; then
	if host_has_vcan; then mode=host; else mode=vm; fi
fi
case "$mode" in host | vm) ;; *) vm_die "FOOTFALL_HIL_MODE must be auto, host or vm, not '$mode'" ;; esac

if [ "${1:-}" = --mode ]; then
	echo "$mode"
	exit 0
fi
[ $# -ge 1 ] || { echo "usage: ${0##*/} BINARY [ARGS...] | --mode" >&2; exit 2; }

if [ "$mode" = vm ]; then
	exec "$vm_here/run-in-vm.sh" "$@"
fi
for i in vcan0 vcan1; do
	if ! is_vcan $i; then
		ip link add dev $i type vcan || vm_die "cannot create $i (needs root and a kernel with vcan)"
	fi
	# IFF_UP in flags; vcan's operstate stays "unknown". Bringing it up needs root.
	(($(cat "/sys/class/net/$i/flags") & 1)) ||
		ip link set up dev $i || vm_die "cannot bring $i up (root needed)"
done
exec "$@"
