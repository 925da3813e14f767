#!/bin/sh
# PID 1 of the Footfall HIL VM (busybox sh). Loads the CAN and 9p modules, mounts the host folders
# listed in /etc/footfall/mounts at their host paths, brings up vcan0 and vcan1, runs
# /etc/footfall/cmd with its stdout on ttyS2 and stderr on ttyS3, writes its exit status to ttyS1
# and powers off. Without the status line the host counts the run as failed, so a VM that dies or
# hangs cannot pass.
export PATH=/bin HOME=/tmp
unset TERM

report() {
	echo "FOOTFALL_RC=$1" >/dev/ttyS1
	sync
	poweroff -f
}
fail() {
	echo "vm init: $*" >/dev/ttyS3
	# 125: the VM itself failed, the command never ran (git bisect's "cannot test" code).
	report 125
}

mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
mount -t tmpfs tmpfs /tmp
# Raw ports: no \n -> \r\n, no echo, so the bytes the command writes arrive unchanged.
for p in 1 2 3; do stty -F /dev/ttyS$p raw -echo || fail "stty ttyS$p"; done

while read -r m; do
	insmod "/lib/modules/$m" || fail "insmod $m"
done </etc/footfall/modules

while read -r tag path; do
	mkdir -p "$path" || fail "mkdir $path"
	mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,cache=none "$tag" "$path" ||
		fail "mount 9p $tag at $path"
done </etc/footfall/mounts

ip link set up dev lo || fail "lo up"
for i in vcan0 vcan1; do
	{ ip link add dev $i type vcan && ip link set up dev $i; } || fail "create $i"
done

# Not ttys: the command sees pipes, as under CI, so test harnesses print no colours.
mkfifo /tmp/out /tmp/err || fail mkfifo
cat /tmp/out >/dev/ttyS2 &
out_pid=$!
cat /tmp/err >/dev/ttyS3 &
err_pid=$!
sh /etc/footfall/cmd >/tmp/out 2>/tmp/err
rc=$?
# Each cat's last close of its tty waits until the UART has sent everything.
wait $out_pid
wait $err_pid
# What the kernel said that a test cannot see: an allocation that failed (a frame the CAN core
# could not clone is lost without any counter), the OOM killer; and, when the command failed, the
# log's tail.
{
	dmesg | grep -iE 'allocation failure|unable to allocate|out of memory|oom-kill|invoked oom'
	if [ "$rc" -ne 0 ]; then dmesg | tail -n 30; fi
} >/tmp/kernel-log
if [ -s /tmp/kernel-log ]; then
	{
		echo "vm: the guest kernel's log:"
		sed 's/^/  kernel| /' /tmp/kernel-log
	} >/dev/ttyS3
fi
report $rc
