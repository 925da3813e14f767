#!/usr/bin/env bash
# Prepares the small Linux VM in which the vcan tests run (docs/architecture.md, "vcan in CI"): the generic
# Debian kernel unpacked to a bootable vmlinux, the CAN and 9p modules, and a busybox initramfs
# whose /init is .ci/vm/init.sh. Everything lands in $FOOTFALL_VM_DIR (default target/vm/).
# Idempotent: when nothing changed it only checks a stamp and returns in a fraction of a second.
#   bash .ci/vm/setup.sh          # prints the directory of the ready VM on stdout
# Needs root (or sudo) only to install missing Debian packages.
set -euo pipefail
# shellcheck source=common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"

# Debian packages the VM is made from (docs/architecture.md, "vcan in CI").
vm_packages=(qemu-system-x86 busybox-static cpio kmod xz-utils)

# Modules the guest loads; modprobe --show-depends adds what they need (netfs, fscache, virtio_ring...).
# can + can-raw: PF_CAN raw sockets; can-dev + vcan: the virtual bus; the rest: the 9p shared folder.
vm_modules=(can can-raw can-dev vcan virtio_pci 9pnet_virtio 9p)

started=$(vm_now)
mkdir -p "$VM_DIR"
# One setup at a time: two test runners starting together must not build over each other.
exec 9>"$VM_DIR/.lock"
flock 9

as_root() {
	if [ "$(id -u)" -eq 0 ]; then "$@"
	elif command -v sudo >/dev/null; then sudo "$@"
	else vm_die "need root to run: $*"
	fi
}

# 1. Debian packages, only the missing ones.
missing=()
for p in "${vm_packages[@]}"; do
	[ "$(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null)" = installed ] || missing+=("$p")
done
apt_updated=
apt_update() {
	[ -n "$apt_updated" ] && return 0
	vm_log "apt-get update"
	as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
	apt_updated=1
}
if [ ${#missing[@]} -gt 0 ]; then
	apt_update
	vm_log "installing ${missing[*]}"
	as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
		"${missing[@]}" >/dev/null
fi

# 2. Is the VM of this setup script and init already built? The stamp hashes both.
stamp=$(cat "$vm_here/setup.sh" "$vm_here/init.sh" | sha256sum | cut -c1-16)
if [ -f "$VM_DIR/current" ]; then
	cur="$VM_DIR/$(cat "$VM_DIR/current")"
	if [ -f "$cur/stamp" ] && [ "$(cat "$cur/stamp")" = "$stamp" ] &&
		[ -f "$cur/vmlinux" ] && [ -f "$cur/initramfs.cpio" ]; then
		printf '%s\n' "$cur"
		exit 0
	fi
fi

# 3. The kernel: the generic flavour (the cloud one has neither CAN nor 9p), pinned to one build so
# that CI cannot change under an unchanged tree (linux-image-amd64 follows every security update).
# The pin is bookworm's point-release kernel in the main archive, which outlives the security
# archive's builds. FOOTFALL_VM_KERNEL_PKG (and FOOTFALL_VM_KERNEL_VERSION) choose another.
vm_kernel_pkg=linux-image-6.1.0-50-amd64
vm_kernel_version=6.1.176-1
kpkg=${FOOTFALL_VM_KERNEL_PKG:-$vm_kernel_pkg}
if [ -n "${FOOTFALL_VM_KERNEL_PKG:-}" ]; then kversion=${FOOTFALL_VM_KERNEL_VERSION:-}
else kversion=${FOOTFALL_VM_KERNEL_VERSION:-$vm_kernel_version}
fi

dl="$VM_DIR/dl"
mkdir -p "$dl"
# The cached .deb of PACKAGE at VERSION (any version if empty).
cached_deb() { find "$dl" -maxdepth 1 -name "${1}_${2:-*}_*.deb" | sort | tail -n 1; }
# apt-get download PACKAGE[=VERSION] into $dl; quiet on success. _apt may not read target/, hence
# the harmless "unsandboxed" notice, silenced here.
download() {
	(cd "$dl" && apt-get download -qq "$1" 2>&1 | grep -v 'unsandboxed' >&2; exit "${PIPESTATUS[0]}")
}
want=$kpkg${kversion:+=$kversion}
deb=$(cached_deb "$kpkg" "$kversion")
if [ -z "$deb" ]; then
	vm_log "downloading $want"
	if ! download "$want" 2>/dev/null; then
		apt_update
		download "$want" || true
	fi
	deb=$(cached_deb "$kpkg" "$kversion")
fi
if [ -z "$deb" ] && [ -z "${FOOTFALL_VM_KERNEL_PKG:-}" ]; then
	# The pin is no longer served (a point release replaced it; the archive keeps one build).
	# Fall back to linux-image-amd64's kernel, loudly, unless told to insist on the pin.
	apt_update
	current=$(apt-cache depends linux-image-amd64 |
		awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9].*-amd64$/ { print $2; exit }')
	msg="the pinned VM kernel $want is no longer served by the Debian archive"
	[ -z "${FOOTFALL_VM_KERNEL_STRICT:-}" ] || vm_die "$msg (FOOTFALL_VM_KERNEL_STRICT is set)"
	[ -n "$current" ] || vm_die "$msg, and 'apt-cache depends linux-image-amd64' names no kernel"
	vm_log "WARNING: $msg; booting linux-image-amd64's $current instead."
	vm_log "WARNING: the HIL results are then those of another kernel: once they pass, pin it in"
	vm_log "WARNING: .ci/vm/setup.sh (vm_kernel_pkg, vm_kernel_version: 'apt-cache policy $current')."
	kpkg=$current
	kversion=
	deb=$(cached_deb "$kpkg")
	[ -n "$deb" ] || download "$kpkg" || vm_die "apt-get download $kpkg failed"
	deb=$(cached_deb "$kpkg")
fi
[ -n "$deb" ] || vm_die "apt-get download $want left no .deb in $dl: is the package name right ('apt-cache policy $kpkg')?"
kver=${kpkg#linux-image-}

work=$(mktemp -d "$VM_DIR/build.XXXXXX")
trap 'rm -rf "$work"' EXIT
vm_log "unpacking ${deb##*/}"
dpkg -x "$deb" "$work/deb"
# The .deb ships no modules.dep: make one, or modprobe cannot resolve dependencies.
depmod -b "$work/deb" "$kver"

# 4. The modules in load order, dependencies first, each once.
out="$work/out"
init="$work/initramfs"
mkdir -p "$out" "$init"/{bin,dev,etc/footfall,lib/modules,mnt,proc,sys,tmp}
order=()
for m in "${vm_modules[@]}"; do
	deps=$(modprobe -C /dev/null -d "$work/deb" -S "$kver" --show-depends "$m") ||
		vm_die "module $m not in $kpkg"
	while read -r verb path _; do
		[ "$verb" = insmod ] || continue # "builtin NAME": nothing to load
		name=${path##*/}
		case " ${order[*]} " in *" $name "*) continue ;; esac
		case "$name" in *.ko) ;; *) vm_die "$name: compressed modules are not handled" ;; esac
		cp "$path" "$init/lib/modules/$name"
		order+=("$name")
	done <<<"$deps"
done
printf '%s\n' "${order[@]}" >"$init/etc/footfall/modules"
vm_log "modules: ${order[*]}"

# 5. The uncompressed kernel: TCG spends ~3 s decompressing a bzImage at every boot.
vmlinuz="$work/deb/boot/vmlinuz-$kver"
[ -f "$vmlinuz" ] || vm_die "no $vmlinuz in $kpkg"
found=
for off in $(LC_ALL=C grep -obUaP '\xFD7zXZ\x00' "$vmlinuz" | cut -d: -f1 | head -n 4); do
	# --single-stream: the bzImage goes on after the payload's xz stream.
	tail -c +$((off + 1)) "$vmlinuz" | xz -dc --single-stream >"$out/vmlinux" 2>/dev/null || true
	if [ "$(head -c 4 "$out/vmlinux" | od -An -tx1 | tr -d ' ')" = 7f454c46 ]; then found=1; break; fi
done
[ -n "$found" ] || vm_die "no xz-compressed ELF kernel found in $vmlinuz"

# 6. The initramfs: static busybox with its applets, a console node, the init script.
busybox=/bin/busybox
dpkg-query -L busybox-static 2>/dev/null | grep -qx /bin/busybox || vm_die "busybox-static not installed"
cp "$busybox" "$init/bin/busybox"
for a in $("$busybox" --list); do
	[ "$a" = busybox ] || ln -s busybox "$init/bin/$a"
done
for a in sh insmod mount ip stty mkfifo cat poweroff sync dmesg grep sed tail; do
	[ -e "$init/bin/$a" ] || vm_die "busybox lacks the applet $a"
done
# The kernel opens /dev/console for init's stdio before devtmpfs is mounted.
as_root mknod -m 600 "$init/dev/console" c 5 1
install -m 755 "$vm_here/init.sh" "$init/init"
(cd "$init" && find . | LC_ALL=C sort | cpio -o -H newc -R 0:0 --quiet) >"$out/initramfs.cpio"
# The kernel's package and its .deb (name_version_arch): what hil.sh prints.
printf '%s\n' "$kpkg" "${deb##*/}" >"$out/kernel"
printf '%s\n' "$stamp" >"$out/stamp"

# 7. Publish atomically: a runner sees the old VM or the new one, never half of one.
rm -rf "$VM_DIR/$kver.old"
[ -d "$VM_DIR/$kver" ] && mv "$VM_DIR/$kver" "$VM_DIR/$kver.old"
mv "$out" "$VM_DIR/$kver"
rm -rf "$VM_DIR/$kver.old"
printf '%s\n' "$kver" >"$VM_DIR/current.tmp" && mv "$VM_DIR/current.tmp" "$VM_DIR/current"
vm_log "VM built in $VM_DIR/$kver ($(vm_elapsed "$started") s)"
printf '%s\n' "$VM_DIR/$kver"
