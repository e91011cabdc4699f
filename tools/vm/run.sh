#!/usr/bin/env bash
# Real-kernel test tier: boots Debian's own kernel under QEMU (TCG; KVM hangs nested here) with
# the host root shared read-only (tmpfs overlay on top) and the work tree read-write, runs one
# command inside and returns its exit status. The guest has vcan0 (classic), vcan1 (CAN FD),
# kernel J1939 and, when it could be built, a gpio-sim chip driver.
#
#   tools/vm/run.sh --install           apt-get the packages this tier needs (as root), then exit
#   tools/vm/run.sh hil [-- PYTEST...]  pytest hil_tests/kernel and hil_tests/isobus (fieldgridd
#                                       and the AgIsoStack++ peers on vcan0) inside, e.g.
#                                       hil -- -k vcan
#   tools/vm/run.sh CMD [ARGS...]       any command inside (cwd = the work tree), e.g. sh -c '...'
#
# Options (before the command): --mem MB (default 1024), --smp N (2), --timeout S (600),
# --kernel VERSION (default: the newest installed linux-image with vcan), --rebuild (the cached
# files below, also after a failed gpio-sim build). The initramfs and the gpio-sim module are
# built once per kernel and cached under build/vm/ (the initramfs again when this script
# changes). FIELDGRID_BUILD_DIR selects the binaries `hil` tests (default build/host).
# Boot-to-exit and the whole run are timed on stderr; exit status 125 = the VM failed.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
VMDIR="$ROOT/build/vm"
source "$ROOT/tools/debian-packages.sh"
PACKAGES=(qemu-system-x86 linux-image-amd64 busybox-static kmod cpio linux-source-6.1
          linux-headers-amd64 libgpiod-dev gpiod can-utils xz-utils make gcc)

log() { echo "vm: $*" >&2; }
die() { echo "vm: error: $*" >&2; exit 125; }

install_packages() {
  install_debian_packages vm "${PACKAGES[@]}" || exit 125
}

MEM=1024 SMP=2 TIMEOUT=600 KVER="" REBUILD=0
while (($#)); do
  case "$1" in
    --install) install_packages; exit 0 ;;
    --mem) MEM="$2"; shift 2 ;;
    --smp) SMP="$2"; shift 2 ;;
    --timeout) TIMEOUT="$2"; shift 2 ;;
    --kernel) KVER="$2"; shift 2 ;;
    --rebuild) REBUILD=1; shift ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0 ;;
    --) shift; break ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) break ;;
  esac
done
(($#)) || die "no command (see --help)"

mapfile -t MISSING < <(missing_debian_packages "${PACKAGES[@]}")
((${#MISSING[@]} == 0)) || die "missing packages ${MISSING[*]}: run tools/vm/run.sh --install (as root)"

# The kernel: the newest installed Debian image whose modules include vcan.
if [[ -z "$KVER" ]]; then
  for k in $(ls /lib/modules | sort -rV); do
    if [[ -f /boot/vmlinuz-$k && -n "$(find "/lib/modules/$k/kernel/drivers/net/can" -name 'vcan.ko*' 2>/dev/null)" ]]; then
      KVER="$k"
      break
    fi
  done
fi
[[ -n "$KVER" && -f /boot/vmlinuz-$KVER ]] || die "no Debian kernel with vcan in /boot and /lib/modules (run --install)"
KERNEL="/boot/vmlinuz-$KVER"
mkdir -p "$VMDIR"
INITRAMFS="$VMDIR/initramfs-$KVER.cpio.gz"
GPIOSIM="$VMDIR/gpio-sim-$KVER.ko"

# Stage 1 (in the initramfs): modules for 9p, overlay, vcan, CAN raw, J1939 and configfs; the
# host root read-only with a tmpfs overlay, the work tree read-write at its own path, then
# stage 2 (tools/vm/guest.sh) as PID 1. Both 9p mounts cache loosely (neither tree changes while
# the VM runs; stage 2 syncs before power-off): imports from the venv were 7x faster than with
# cache=mmap.
build_initramfs() {
  local tmp
  tmp="$(mktemp -d "$VMDIR/.initramfs.XXXXXX")"
  mkdir -p "$tmp"/{bin,dev,proc,sys,lower,rw,newroot,modules}
  cp /bin/busybox "$tmp/bin/busybox"
  local n=0 ko
  # modprobe --show-depends lists each module after its dependencies (repeats removed).
  for ko in $(for m in virtio_pci 9pnet_virtio 9p overlay vcan can_raw can_j1939 configfs; do
                modprobe -S "$KVER" --show-depends "$m"; done | awk '$1 == "insmod" && !seen[$2]++ {print $2}'); do
    n=$((n + 1))
    cp "$ko" "$tmp/modules/$(printf '%02d' "$n")-$(basename "$ko")"
  done
  cat > "$tmp/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
panic() { echo "vm stage 1: $*"; echo o > /proc/sysrq-trigger; sleep 60; }
for ko in /modules/*.ko; do insmod "$ko" || panic "insmod $ko failed"; done
work="" run=""
for arg in $(cat /proc/cmdline); do
  case "$arg" in fgwork=*) work="${arg#fgwork=}" ;; fgrun=*) run="${arg#fgrun=}" ;; esac
done
opts="trans=virtio,version=9p2000.L,msize=524288"
mount -t 9p -o "$opts,ro,cache=loose" hostroot /lower || panic "mounting the host root failed"
mount -t tmpfs -o size=512m tmpfs /rw
mkdir -p /rw/upper /rw/work
mount -t overlay overlay -o lowerdir=/lower,upperdir=/rw/upper,workdir=/rw/work /newroot ||
  panic "overlay failed"
mount -t 9p -o "$opts,cache=loose" work "/newroot$work" || panic "mounting the work tree failed"
umount /proc /sys /dev
exec switch_root /newroot /bin/sh "$work/tools/vm/guest.sh" "$work" "$run"
INIT
  chmod +x "$tmp/init"
  (cd "$tmp" && find . -mindepth 1 | cpio -o -H newc --quiet | gzip -1) > "$tmp.cpio.gz"
  mv "$tmp.cpio.gz" "$INITRAMFS"
  rm -rf "$tmp"
  log "built $(realpath --relative-to="$ROOT" "$INITRAMFS") ($n modules)"
}

# gpio-sim is not in Debian's bookworm kernel: build it out of tree from the same version's
# sources. irq_to_desc() is not exported, so irq_sim calls generic_handle_irq().
build_gpiosim() {
  local tmp src="/usr/src/linux-source-6.1.tar.xz"
  tmp="$(mktemp -d "$VMDIR/.gpio-sim.XXXXXX")"
  tar -xJf "$src" -C "$tmp" --strip-components=1 linux-source-6.1/drivers/gpio/gpio-sim.c \
      linux-source-6.1/drivers/gpio/gpiolib.h linux-source-6.1/kernel/irq/irq_sim.c
  mv "$tmp/drivers/gpio/gpio-sim.c" "$tmp/gpio_sim_main.c"
  mv "$tmp/drivers/gpio/gpiolib.h" "$tmp/gpiolib.h"
  sed 's/handle_simple_irq(irq_to_desc(irqnum));/generic_handle_irq(irqnum);/' \
      "$tmp/kernel/irq/irq_sim.c" > "$tmp/irq_sim.c"
  grep -q 'generic_handle_irq(irqnum);' "$tmp/irq_sim.c" || { rm -rf "$tmp"; return 1; }
  printf 'obj-m := gpio-sim.o\ngpio-sim-y := gpio_sim_main.o irq_sim.o\n' > "$tmp/Kbuild"
  if make -s -C "/lib/modules/$KVER/build" M="$tmp" -j2 modules > "$tmp/build.log" 2>&1; then
    mv "$tmp/gpio-sim.ko" "$GPIOSIM"
    rm -rf "$tmp"
    log "built $(realpath --relative-to="$ROOT" "$GPIOSIM")"
    return 0
  fi
  log "gpio-sim build failed (GPIO tests will skip): $(tail -5 "$tmp/build.log")"
  rm -rf "$tmp"
  return 1
}

T0=$(date +%s.%N)
exec 9> "$VMDIR/.lock"
flock 9
((REBUILD)) && rm -f "$INITRAMFS" "$GPIOSIM" "$GPIOSIM.failed"
if [[ ! -f "$INITRAMFS" || "${BASH_SOURCE[0]}" -nt "$INITRAMFS" ]]; then build_initramfs; fi
if [[ ! -f "$GPIOSIM" && ! -f "$GPIOSIM.failed" ]]; then build_gpiosim || touch "$GPIOSIM.failed"; fi
flock -u 9

if [[ "$1" == "hil" ]]; then
  shift
  [[ "${1:-}" == "--" ]] && shift
  # Without the hypothesis plugin (unused here): a third of pytest's start-up, slow when emulated.
  # hil_tests/isobus: AgIsoStack++'s own SocketCAN interface on the real vcan0, its peers'
  # self-tests and fieldgridd's VT and TC clients against its VT and TC servers.
  set -- "$ROOT/.venv/bin/python" -m pytest -q -p no:hypothesispytest hil_tests/kernel \
    hil_tests/isobus \
    --build-dir "${FIELDGRID_BUILD_DIR:-build/host}" \
    --can socketcan:vcan0 --sensor-can socketcan:vcan1,fd "$@"
fi

RUN="$(mktemp -d "$VMDIR/run.XXXXXX")"
trap 'rm -rf "$RUN"' EXIT
{
  echo "cd $(printf '%q' "$ROOT")"
  printf '%q ' "$@"
  echo
} > "$RUN/cmd"
[[ -f "$GPIOSIM" ]] && echo "$GPIOSIM" > "$RUN/gpio-sim"

T1=$(date +%s.%N)
set +e
timeout -k 5 "$TIMEOUT" qemu-system-x86_64 -accel tcg,thread=multi -cpu max -m "$MEM" -smp "$SMP" \
  -nographic -no-reboot -nodefaults -serial stdio -bios /usr/share/qemu/qboot.rom \
  -kernel "$KERNEL" -initrd "$INITRAMFS" \
  -append "console=ttyS0 panic=-1 quiet loglevel=3 fgwork=$ROOT fgrun=$RUN" \
  -virtfs local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap \
  -virtfs "local,path=$ROOT,mount_tag=work,security_model=none,multidevs=remap" < /dev/null
qemu_rc=$?
set -e
T2=$(date +%s.%N)
if [[ -f "$RUN/status" ]]; then
  rc="$(cat "$RUN/status")"
else
  log "no exit status from the guest (qemu exit $qemu_rc$([[ $qemu_rc == 124 ]] && echo ", timed out after ${TIMEOUT}s"))"
  rc=125
fi
log "$(awk -v k="$KVER" -v a="$T0" -v b="$T1" -v c="$T2" -v rc="$rc" 'BEGIN {
  printf "kernel %s: boot-to-exit %.1f s, whole run %.1f s, exit status %s", k, c - b, c - a, rc }')"
exit "$rc"
