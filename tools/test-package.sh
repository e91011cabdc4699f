#!/usr/bin/env bash
# Builds the fieldgridd Debian package (target fieldgridd + cpack) and checks it without
# touching this machine's dpkg database or systemd:
#   - control fields, conffiles, maintainer scripts, the exact file list with modes, the
#     binary (architecture, stripped, no sanitizer, Depends covering its glibc/libstdc++);
#   - installed into a throw-away root (dpkg --root --force-script-chrootless: the maintainer
#     scripts run with DPKG_ROOT): files, status, conffiles, the enablement link, the installed
#     daemon validating the installed configuration;
#   - the unit file through `systemd-analyze verify` (no output allowed) and its key settings;
#   - upgrade (local configuration kept, unchanged conffiles updated, a conflicting one kept
#     with the new default beside it as .dpkg-dist), roll-back to the original package,
#     remove (configuration, enablement and state kept), purge (nothing left).
# Prints one line per check; exits non-zero when any failed.
#
# Usage: tools/test-package.sh [--arch amd64|arm64] [--build-dir DIR] [--keep]
#   amd64 builds in build/host (the host preset's directory), arm64 in build/aarch64 with
#   tools/cmake/aarch64-linux-gnu.cmake (the aarch64 preset's), unless --build-dir is given.
#   --keep leaves the throw-away roots in place and prints where they are.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

arch=amd64 build_dir="" keep=0
while (($#)); do
  case "$1" in
    --arch) arch="${2:-}"; shift 2 || shift ;;
    --build-dir) build_dir="${2:-}"; shift 2 || shift ;;
    --keep) keep=1; shift ;;
    -h | --help) sed -n '2,18p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "test-package: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$arch" in
  amd64) machine="Advanced Micro Devices X86-64"; default_dir=build/host; toolchain="" ;;
  arm64) machine="AArch64"; default_dir=build/aarch64
         toolchain="$ROOT/tools/cmake/aarch64-linux-gnu.cmake" ;;
  *) echo "test-package: --arch must be amd64 or arm64" >&2; exit 2 ;;
esac
build_dir="${build_dir:-$ROOT/$default_dir}"
if [[ $(id -u) -ne 0 ]]; then
  echo "test-package: run as root (dpkg writes root-owned files into the throw-away root)" >&2
  exit 2
fi
for tool in cmake cpack dpkg dpkg-deb dpkg-shlibdeps readelf systemd-analyze; do
  command -v "$tool" >/dev/null || { echo "test-package: $tool not found" >&2; exit 2; }
done

passed=0 failed=0
ok() { passed=$((passed + 1)); echo "ok   $*"; }
bad() { failed=$((failed + 1)); echo "FAIL $*"; }
# check DESCRIPTION CMD...: one check line from a command's status.
check() {
  local what="$1"
  shift
  if "$@"; then ok "$what"; else bad "$what"; fi
}
# same NAME GOT WANT: equality check that shows both sides on failure.
same() {
  if [[ "$2" == "$3" ]]; then ok "$1"; else bad "$1"; printf '     got:  %s\n     want: %s\n' "$2" "$3"; fi
}

work="$(mktemp -d "${TMPDIR:-/tmp}/fieldgrid-package.XXXXXX")"
cleanup() {
  if ((keep)); then echo "test-package: kept $work"; else rm -rf "$work"; fi
}
trap cleanup EXIT

# --- build ---------------------------------------------------------------------------------
jobs="$(nproc)"
((jobs > 2)) && jobs=2
echo "test-package: building fieldgridd ($arch) in $build_dir"
if [[ ! -f "$build_dir/build.ninja" ]]; then
  cmake -S "$ROOT" -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    ${toolchain:+-DCMAKE_TOOLCHAIN_FILE="$toolchain"} >"$work/configure.log" 2>&1 ||
    { cat "$work/configure.log"; echo "test-package: configure failed" >&2; exit 1; }
fi
cmake --build "$build_dir" --target fieldgridd -j "$jobs" >"$work/build.log" 2>&1 ||
  { tail -n 40 "$work/build.log"; echo "test-package: build failed" >&2; exit 1; }
rm -f "$build_dir"/packages/fieldgridd_*.deb
(cd "$build_dir" && cpack --config CPackConfig.cmake) >"$work/cpack.log" 2>&1 ||
  { cat "$work/cpack.log"; echo "test-package: cpack failed" >&2; exit 1; }
debs=("$build_dir"/packages/fieldgridd_*_"$arch".deb)
if [[ ${#debs[@]} -ne 1 || ! -f "${debs[0]}" ]]; then
  echo "test-package: expected one fieldgridd_*_$arch.deb in $build_dir/packages" >&2
  ls -l "$build_dir/packages" >&2
  exit 1
fi
deb="${debs[0]}"
echo "test-package: $deb ($(stat -c %s "$deb") bytes)"

# --- control --------------------------------------------------------------------------------
field() { dpkg-deb -f "$1" "$2"; }
project_version="$(sed -n 's/^CMAKE_PROJECT_VERSION:[A-Z]*=//p' "$build_dir/CMakeCache.txt")"
release="$(sed -n 's/^FIELDGRID_PACKAGE_RELEASE:[A-Z]*=//p' "$build_dir/CMakeCache.txt")"
version="$(field "$deb" Version)"
same "control: Package" "$(field "$deb" Package)" fieldgridd
same "control: Version = project version - release" "$version" "$project_version-$release"
same "control: Architecture" "$(field "$deb" Architecture)" "$arch"
check "control: Maintainer set" test -n "$(field "$deb" Maintainer)"
depends="$(field "$deb" Depends)"
check "control: Depends names libc6, libstdc++6, libgcc-s1 ($depends)" \
  bash -c '[[ "$1" == *"libc6 (>= "* && "$1" == *"libstdc++6 (>= "* && "$1" == *libgcc-s1* ]]' _ "$depends"
dpkg-deb -e "$deb" "$work/control"
same "control: conffiles" "$(cat "$work/control/conffiles")" \
  "$(printf '%s\n' /etc/fieldgrid/fieldgridd.toml /etc/fieldgrid/fieldgridd.env)"
for s in postinst prerm postrm; do
  check "control: $s is an executable POSIX sh script" \
    bash -c '[[ -x "$1" && "$(head -n 1 "$1")" == "#!/bin/sh" ]] && sh -n "$1"' _ "$work/control/$s"
done

# --- contents -------------------------------------------------------------------------------
listing="$(dpkg-deb --fsys-tarfile "$deb" | tar -tvf - | awk '$1 !~ /^d/ {print $1, $2, $6}' | sort -k3)"
want_listing="$(sort -k3 <<'EOF'
-rw-r--r-- root/root ./etc/fieldgrid/fieldgridd.env
-rw-r--r-- root/root ./etc/fieldgrid/fieldgridd.toml
-rw-r--r-- root/root ./lib/systemd/system/fieldgridd.service
-rwxr-xr-x root/root ./usr/bin/fieldgridd
-rw-r--r-- root/root ./usr/share/doc/fieldgridd/configuration.md
-rw-r--r-- root/root ./usr/share/doc/fieldgridd/copyright
-rw-r--r-- root/root ./usr/share/doc/fieldgridd/deployment.md
-rw-r--r-- root/root ./usr/share/doc/fieldgridd/reliability.md
-rw-r--r-- root/root ./usr/share/doc/fieldgridd/examples/80-fieldgrid-can0.network
-rw-r--r-- root/root ./usr/share/doc/fieldgridd/examples/80-fieldgrid-can1.network
-rw-r--r-- root/root ./usr/share/doc/fieldgridd/examples/fieldgridd.toml
-rw-r--r-- root/root ./usr/share/fieldgrid/vt/default.fgvp
EOF
)"
same "contents: exactly the expected files, modes and owners" "$listing" "$want_listing"

dpkg-deb -x "$deb" "$work/x"
bin="$work/x/usr/bin/fieldgridd"
same "binary: ELF machine" "$(readelf -h "$bin" | sed -n 's/^ *Machine: *//p')" "$machine"
check "binary: stripped (no .symtab)" bash -c '! readelf -S "$1" | grep -q "\.symtab"' _ "$bin"
needed="$(readelf -d "$bin" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p' | tr '\n' ' ')"
check "binary: no sanitizer runtime (NEEDED: $needed)" bash -c '[[ "$1" != *asan* && "$1" != *ubsan* ]]' _ "$needed"
# Every shared library the binary loads must come from a package it depends on.
for lib in $needed; do
  case "$lib" in
    libc.so.* | libm.so.* | libpthread.so.* | libdl.so.* | librt.so.*) pkg=libc6 ;;
    libstdc++.so.6) pkg=libstdc++6 ;;
    libgcc_s.so.1) pkg=libgcc-s1 ;;
    libgpiod.so.2 | libgpiodcxx.so.1) pkg=libgpiod2 ;;  # Debian 12 ships both in libgpiod2
    *) pkg="(unknown: add it to this list and to the package's Depends)" ;;
  esac
  check "binary: $lib is in Depends ($pkg)" \
    bash -c '[[ ", $1," == *", $2 "* ]]' _ "$depends" "$pkg"
done
# The Depends versions must cover the newest symbol versions the binary uses.
glibc_max="$(readelf -V --wide "$bin" | grep -o 'GLIBC_2\.[0-9]*' | sed 's/GLIBC_//' | sort -V | tail -n 1)"
glibcxx_max="$(readelf -V --wide "$bin" | grep -o 'GLIBCXX_3\.4\.[0-9]*' | sed 's/GLIBCXX_3\.4\.//' | sort -n | tail -n 1)"
libc_dep="$(sed -n 's/.*libc6 (>= \([^)]*\)).*/\1/p' <<<"$depends")"
stdcxx_dep="$(sed -n 's/.*libstdc++6 (>= \([^)]*\)).*/\1/p' <<<"$depends")"
check "binary: needs glibc $glibc_max, Depends libc6 (>= $libc_dep)" \
  dpkg --compare-versions "$libc_dep" ge "$glibc_max"
# GLIBCXX_3.4.N first shipped with GCC: 26 -> 9, 28 -> 10, 29 -> 11, 30 -> 12, 31 -> 13.
case "$glibcxx_max" in
  2[0-6]) gcc_needed=9 ;; 27 | 28) gcc_needed=10 ;; 29) gcc_needed=11 ;; 30) gcc_needed=12 ;;
  31) gcc_needed=13 ;; *) gcc_needed=999 ;;
esac
check "binary: needs GLIBCXX_3.4.$glibcxx_max (GCC $gcc_needed), Depends libstdc++6 (>= $stdcxx_dep)" \
  dpkg --compare-versions "$stdcxx_dep" ge "$gcc_needed"

# --- install into a throw-away root -----------------------------------------------------------
# The host's own state, compared at the end: nothing here may change it.
host_state() {
  dpkg-query -W -f='${Status} ${Version}\n' fieldgridd 2>&1
  ls -ld /etc/fieldgrid /lib/systemd/system/fieldgridd.service /var/lib/fieldgrid \
    /etc/systemd/system/multi-user.target.wants/fieldgridd.service 2>&1
}
host_before="$(host_state)"

R="$work/root"
mkdir -p "$R/var/lib/dpkg/updates" "$R/var/lib/dpkg/info" "$R/var/lib/dpkg/triggers" "$R/var/log"
touch "$R/var/lib/dpkg/status" "$R/var/lib/dpkg/available"
# No dependencies in an empty root; an arm64 package on an amd64 dpkg; non-interactive
# conffile handling exactly as tools/deploy.sh does it.
DPKG=(dpkg --root="$R" --force-script-chrootless --force-depends --force-confdef --force-confold)
[[ "$arch" != "$(dpkg --print-architecture)" ]] && DPKG+=(--force-architecture)
dpkg_in_root() { env DEBIAN_FRONTEND=noninteractive "${DPKG[@]}" "$@" </dev/null >>"$work/dpkg.log" 2>&1; }
status_of() { dpkg-query --admindir="$R/var/lib/dpkg" -W -f='${Status} ${Version}' fieldgridd 2>/dev/null; }

check "install: dpkg --root -i" dpkg_in_root -i "$deb"
same "install: status" "$(status_of)" "install ok installed $version"
while read -r _ _ path; do
  check "install: ${path#.} present" test -f "$R/${path#./}"
done <<<"$want_listing"
conffiles_status="$(dpkg-query --admindir="$R/var/lib/dpkg" -W -f='${Conffiles}' fieldgridd | awk 'NF {print $1}')"
same "install: conffiles registered" "$conffiles_status" \
  "$(printf '%s\n' /etc/fieldgrid/fieldgridd.toml /etc/fieldgrid/fieldgridd.env)"
wants="$R/etc/systemd/system/multi-user.target.wants/fieldgridd.service"
same "install: postinst enabled the unit (multi-user.target.wants link)" \
  "$(readlink "$wants" 2>&1)" /lib/systemd/system/fieldgridd.service

run_installed() {
  if [[ "$arch" == "$(dpkg --print-architecture)" ]]; then
    "$R/usr/bin/fieldgridd" "$@"
  elif [[ "$arch" == arm64 ]] && command -v qemu-aarch64-static >/dev/null; then
    # the cross sysroot's libc, not a multiarch libc6:arm64 (tools/cmake/aarch64-linux-gnu.cmake)
    qemu-aarch64-static -L /usr/aarch64-linux-gnu -E LD_LIBRARY_PATH=/lib:/usr/lib/aarch64-linux-gnu \
      "$R/usr/bin/fieldgridd" "$@"
  else
    return 77
  fi
}
out="$(run_installed --check-config "$R/etc/fieldgrid/fieldgridd.toml" 2>&1)"
rc=$?
if ((rc == 77)); then
  echo "skip installed daemon run: no way to run an $arch binary here (qemu-user-static)"
else
  same "install: the installed daemon validates the installed configuration" \
    "$rc $out" "0 $R/etc/fieldgrid/fieldgridd.toml: valid"
  # The packaged VT pool is the one the reference configuration's implement needs.
  { cat "$R/etc/fieldgrid/fieldgridd.toml"
    printf '[vt]\nenabled = true\nobject_pool = "%s"\n' "$R/usr/share/fieldgrid/vt/default.fgvp"
  } >"$work/vt.toml"
  out="$(run_installed --check-config "$work/vt.toml" 2>&1)"
  same "install: the packaged VT pool fits the reference configuration" "$? ${out##*$'\n'}" \
    "0 $work/vt.toml: valid"
fi

# --- the unit ---------------------------------------------------------------------------------
# verify in a copy of the root that also holds the host's targets and slices: the unit's
# dependencies must resolve and ExecStart= must be an executable in that root.
V="$work/verify"
cp -a "$R" "$V"
mkdir -p "$V/usr/lib/systemd/system"
cp -P /lib/systemd/system/*.target /lib/systemd/system/*.slice \
  /lib/systemd/system/systemd-journald*.socket /lib/systemd/system/systemd-journald.service \
  "$V/usr/lib/systemd/system/" 2>/dev/null
verify_out="$(cd "$work" && systemd-analyze --root="$V" verify fieldgridd.service 2>&1)"
rc=$?
same "unit: systemd-analyze verify (status and output)" "$rc${verify_out:+ $verify_out}" 0
unit="$R/lib/systemd/system/fieldgridd.service"
for line in Type=notify NotifyAccess=main WatchdogSec=2s Restart=on-failure \
  RestartPreventExitStatus=2 EnvironmentFile=/etc/fieldgrid/fieldgridd.env \
  StateDirectory=fieldgrid DynamicUser=yes WantedBy=multi-user.target \
  'ExecStart=/usr/bin/fieldgridd --config /etc/fieldgrid/fieldgridd.toml --isobus ${FIELDGRIDD_ISOBUS} $FIELDGRIDD_OPTIONS'; do
  check "unit: $line" grep -qxF -- "$line" "$unit"
done
same "unit: default ISOBUS channel in the environment file" \
  "$(grep -E '^FIELDGRIDD_(ISOBUS|OPTIONS)=' "$R/etc/fieldgrid/fieldgridd.env" | tr '\n' ' ')" \
  "FIELDGRIDD_ISOBUS=socketcan:can0 FIELDGRIDD_OPTIONS= "
exposure="$(cd "$work" && systemd-analyze security --offline=yes --root="$V" fieldgridd.service 2>&1 |
  sed -n 's/.*Overall exposure level for fieldgridd.service: //p')"
echo "info systemd-analyze security: overall exposure $exposure (0 = locked down, 10 = exposed)"

# --- upgrade, roll back, remove, purge -----------------------------------------------------------
# repack OUT VERSION [EDIT-COMMAND]: the package with another version (and changed contents).
repack() {
  local dir="$work/repack-$2"
  rm -rf "$dir"
  dpkg-deb -R "$deb" "$dir" || return 1
  sed -i "s/^Version: .*/Version: $2/" "$dir/DEBIAN/control"
  if (($# > 2)); then (cd "$dir" && eval "$3") || return 1; fi
  (cd "$dir" && find . -type f ! -path './DEBIAN/*' -printf '%P\0' | sort -z | xargs -0 md5sum >DEBIAN/md5sums)
  dpkg-deb --root-owner-group -b "$dir" "$1" >/dev/null
}
toml="$R/etc/fieldgrid/fieldgridd.toml"
env_file="$R/etc/fieldgrid/fieldgridd.env"
sed -i 's/^preferred_address = 128 /preferred_address = 130 /' "$toml"
check "upgrade: local change made (preferred_address = 130)" grep -q '^preferred_address = 130 ' "$toml"

v2="$version+test2"
repack "$work/v2.deb" "$v2"
check "upgrade: dpkg -i $v2 (same conffiles)" dpkg_in_root -i "$work/v2.deb"
same "upgrade: status" "$(status_of)" "install ok installed $v2"
check "upgrade: local configuration kept" grep -q '^preferred_address = 130 ' "$toml"

v3="$version+test3"
repack "$work/v3.deb" "$v3" \
  "sed -i 's/^preferred_address = 128 /preferred_address = 129 /' etc/fieldgrid/fieldgridd.toml &&
   echo '# new default in $v3' >> etc/fieldgrid/fieldgridd.env"
check "upgrade: dpkg -i $v3 (both conffiles changed by the package)" dpkg_in_root -i "$work/v3.deb"
same "upgrade: status" "$(status_of)" "install ok installed $v3"
check "upgrade: locally changed conffile kept (--force-confold)" grep -q '^preferred_address = 130 ' "$toml"
check "upgrade: ... and the package's version beside it (.dpkg-dist)" \
  grep -q '^preferred_address = 129 ' "$toml.dpkg-dist"
check "upgrade: unchanged conffile follows the package (--force-confdef)" \
  grep -qxF "# new default in $v3" "$env_file"

rm -f "$toml.dpkg-dist"
check "roll back: dpkg -i the original $version (a downgrade)" dpkg_in_root -i "$deb"
same "roll back: status" "$(status_of)" "install ok installed $version"
check "roll back: local configuration kept" grep -q '^preferred_address = 130 ' "$toml"
check "roll back: binary is the original's" cmp -s "$R/usr/bin/fieldgridd" "$bin"

# A persisted map (DynamicUser= keeps it in /var/lib/private, /var/lib/fieldgrid links there).
mkdir -p "$R/var/lib/private/fieldgrid"
ln -s private/fieldgrid "$R/var/lib/fieldgrid"
echo map >"$R/var/lib/private/fieldgrid/snapshot.bin"
check "remove: dpkg -r" dpkg_in_root -r fieldgridd
same "remove: status" "$(status_of)" "deinstall ok config-files $version"
check "remove: binary and unit gone" bash -c '[[ ! -e "$1/usr/bin/fieldgridd" && ! -e "$1/lib/systemd/system/fieldgridd.service" ]]' _ "$R"
check "remove: configuration kept" test -f "$toml" -a -f "$env_file"
check "remove: persisted map kept" test -f "$R/var/lib/fieldgrid/snapshot.bin"
check "remove: enablement kept (a reinstall brings the service back)" test -L "$wants"
check "reinstall after remove" dpkg_in_root -i "$deb"
same "reinstall: status" "$(status_of)" "install ok installed $version"
check "purge: dpkg -P" dpkg_in_root -P fieldgridd
same "purge: status" "$(status_of)" ""
left="$(cd "$R" && find . \( -type f -o -type l \) ! -path './var/lib/dpkg/*' ! -path './var/log/*' | sort)"
same "purge: no file or link left (configuration, enablement, map)" "$left" ""

same "host: dpkg database, /etc, units and /var/lib unchanged" "$(host_state)" "$host_before"

echo
echo "test-package: $arch package $(basename "$deb"): $passed checks passed, $failed failed"
((failed == 0))
