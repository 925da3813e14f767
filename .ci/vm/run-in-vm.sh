#!/usr/bin/env bash
# Runs one program as root inside the HIL VM, where vcan0 and vcan1 exist, and exits with its exit
# status. Its stdout and stderr come through as they are written, kept apart.
#   bash .ci/vm/run-in-vm.sh BINARY [ARGS...]
# Usable as a cargo runner: CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER=$PWD/.ci/vm/run-in-vm.sh
# BINARY may be static (RUSTFLAGS='-C target-feature=+crt-static' with an explicit --target
# x86_64-unknown-linux-gnu) or dynamically linked: then the host's loader and libraries are copied in.
#
# The repository, and the binary's directory when it lies outside, are shared over 9p at the same
# paths as on the host, so absolute paths (CARGO_MANIFEST_DIR, target/) work unchanged, and the
# command starts in the current directory when that is shared, else in the binary's.
#
# Environment: FOOTFALL_*, RUST_BACKTRACE, RUST_LOG, RUST_TEST_* and RUST_MIN_STACK are passed into
# the guest, and the names listed in FOOTFALL_VM_ENV. Settings:
#   FOOTFALL_VM_MEM (512M), FOOTFALL_VM_SMP (2), FOOTFALL_VM_TIMEOUT (seconds, 1800: hil_runner's
#   tests run one at a time, 473 s on a loaded 2-core machine and once over 600 s),
#   FOOTFALL_VM_ACCEL (kvm where the CPU shows vmx/svm and /dev/kvm opens, else tcg),
#   FOOTFALL_VM_VERBOSE=1 (print the guest's console), FOOTFALL_VM_DIR (the VM's cache).
#   FOOTFALL_VM_KERNEL_ARGS (appended to the kernel command line, e.g. "loglevel=7" to debug),
#   FOOTFALL_VM_QEMU_ARGS (more QEMU options, split at blanks).
# Exit status: the program's; 124 if the VM timed out; 125 if the VM failed before or after
# running it (no status reported).
set -euo pipefail
# shellcheck source=common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"

[ $# -ge 1 ] || { echo "usage: ${0##*/} BINARY [ARGS...]" >&2; exit 2; }
started=$(vm_now)
bin=$(realpath -e -- "$1") || vm_die "no such program: $1"
shift
[ -x "$bin" ] || vm_die "not executable: $bin"

vm=$("$vm_here/setup.sh") || vm_die "VM setup failed"

tmp=$(mktemp -d "${TMPDIR:-/tmp}/footfall-vm.XXXXXX")
pids=()
cleanup() {
	for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
	rm -rf "$tmp"
}
trap cleanup EXIT

# Single-quote a word for the guest's sh.
q() { local s=${1//\'/\'\\\'\'}; printf "'%s'" "$s"; }

# Shared folders, each mounted in the guest at its host path. A program outside the repository
# whose folder the guest itself needs (/bin, /etc, ...) is copied in instead of shared over it.
shares=("$vm_repo")
mkdir -p "$tmp/extra/etc/footfall"
guest_bin=$bin
case "$bin" in
"$vm_repo"/*) ;;
/*/*/* | /usr/*) shares+=("$(dirname "$bin")") ;;
*)
	mkdir -p "$tmp/extra/opt/footfall"
	cp "$bin" "$tmp/extra/opt/footfall/"
	guest_bin=/opt/footfall/${bin##*/}
	;;
esac
cwd=$(dirname "$guest_bin")
for d in "${shares[@]}"; do
	case "$PWD/" in "$d"/*) cwd=$PWD ;; esac
done

# What the guest runs, delivered as a second initramfs archive appended to the first.
: >"$tmp/extra/etc/footfall/mounts"
virtfs=()
for i in "${!shares[@]}"; do
	printf 'host%d %s\n' "$i" "${shares[$i]}" >>"$tmp/extra/etc/footfall/mounts"
	# QEMU option values escape a comma by doubling it.
	virtfs+=(-virtfs "local,path=${shares[$i]//,/,,},mount_tag=host$i,security_model=none,id=host$i")
done
{
	printf 'cd %s || exit 125\n' "$(q "$cwd")"
	while IFS= read -r name; do
		case "$name" in
		FOOTFALL_* | RUST_BACKTRACE | RUST_LOG | RUST_TEST_* | RUST_MIN_STACK) printf 'export %s=%s\n' "$name" "$(q "${!name}")" ;;
		esac
	done < <(compgen -e)
	for name in ${FOOTFALL_VM_ENV:-}; do
		[ -n "${!name+x}" ] && printf 'export %s=%s\n' "$name" "$(q "${!name}")"
	done
	printf 'exec %s' "$(q "$guest_bin")"
	for a in "$@"; do printf ' %s' "$(q "$a")"; done
	printf '\n'
} >"$tmp/extra/etc/footfall/cmd"
# A dynamically linked program gets the host's loader and the libraries ldd finds for it, at their
# host paths (plus libgcc_s and libm, which Rust programs it starts will want too).
# The workspace's programs beside a test binary (target/<profile>/footfall-*, which a test may
# start: tests/tests/hil_programs.rs) get theirs too (footfall-sim's plots want fontconfig).
if ldd "$bin" >/dev/null 2>&1; then
	programs=("$bin")
	for p in "$(dirname "$bin")"/../footfall-*; do
		[ -f "$p" ] && [ -x "$p" ] && ldd "$p" >/dev/null 2>&1 && programs+=("$p")
	done
	while read -r lib; do
		[ -e "$lib" ] && cp -L --parents "$lib" "$tmp/extra/"
	done < <({
		for p in "${programs[@]}"; do
			ldd "$p" | awk '$2 == "=>" && $3 ~ /^\// { print $3 } $1 ~ /^\// { print $1 }'
		done
		ldconfig -p | awk '$1 ~ /^lib(gcc_s|m)\.so\.[0-9]+$/ && $NF ~ /x86_64-linux-gnu/ { print $NF }'
	} | sort -u)
fi
(cd "$tmp/extra" && find . | LC_ALL=C sort | cpio -o -H newc -R 0:0 --quiet) >"$tmp/extra.cpio"
# The kernel unpacks concatenated archives in order; later files win.
cat "$vm/initramfs.cpio" "$tmp/extra.cpio" >"$tmp/initrd"

accel=${FOOTFALL_VM_ACCEL:-}
if [ -z "$accel" ]; then
	accel=tcg
	# The /dev/kvm of a nested paravirtual host cannot boot a stock kernel; trust only vmx/svm.
	if grep -qwE 'vmx|svm' /proc/cpuinfo && [ -r /dev/kvm ] && [ -w /dev/kvm ]; then accel=kvm; fi
fi

# panic=-1: a panic ends QEMU at once (-no-reboot) instead of hanging until the timeout.
# cryptomgr.notests, rodata=off: skip the crypto self-tests and the W+X page check, ~0.6 s of CPU
# under TCG (measured with initcall_debug); neither matters to a throw-away test VM.
kernel_args="console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init cryptomgr.notests rodata=off"

# The program's stdout and stderr: guest ttyS2/ttyS3 -> FIFOs -> cat -> our own stdout/stderr.
# QEMU's pipe backend opens NAME.in and NAME.out; it only ever writes NAME.out.
for s in out err; do mkfifo "$tmp/$s.in" "$tmp/$s.out"; done
cat "$tmp/out.out" &
pids+=($!)
cat "$tmp/err.out" >&2 &
pids+=($!)
: >"$tmp/rc"

set +e
# --foreground: QEMU stays in our process group, so Ctrl-C reaches it.
timeout --foreground -k 10 "${FOOTFALL_VM_TIMEOUT:-1800}" qemu-system-x86_64 \
	-nodefaults -display none -no-reboot -accel "$accel" \
	-m "${FOOTFALL_VM_MEM:-512M}" -smp "${FOOTFALL_VM_SMP:-2}" \
	-kernel "$vm/vmlinux" -initrd "$tmp/initrd" \
	-append "$kernel_args ${FOOTFALL_VM_KERNEL_ARGS:-}" \
	-serial "file:$tmp/console" -serial "file:$tmp/rc" \
	-serial "pipe:$tmp/out" -serial "pipe:$tmp/err" \
	"${virtfs[@]}" ${FOOTFALL_VM_QEMU_ARGS:-} </dev/null >"$tmp/qemu.log" 2>&1
qemu_rc=$?
set -e
# QEMU's exit closed the FIFOs' last writer: the cats see EOF once they have passed everything on.
for p in "${pids[@]}"; do wait "$p" || true; done
pids=()

rc=$(grep -ao 'FOOTFALL_RC=[0-9]*' "$tmp/rc" | tail -n 1 | cut -d= -f2 || true)
if [ "${FOOTFALL_VM_VERBOSE:-0}" = 1 ] || [ -z "$rc" ]; then
	vm_log "guest console:"
	sed 's/^/  | /' "$tmp/console" >&2 || true
	[ -s "$tmp/qemu.log" ] && { vm_log "qemu:"; sed 's/^/  | /' "$tmp/qemu.log" >&2; }
fi
if [ -z "$rc" ]; then
	if [ "$qemu_rc" -eq 124 ]; then
		vm_log "${bin##*/}: VM timed out after ${FOOTFALL_VM_TIMEOUT:-1800} s"
		exit 124
	fi
	vm_log "${bin##*/}: the VM reported no exit status (qemu exit $qemu_rc)"
	exit 125
fi
vm_log "${bin##*/}: exit $rc, VM ($accel) $(vm_elapsed "$started") s"
exit "$rc"
