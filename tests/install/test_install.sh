#!/usr/bin/env bash
# `cmake --install` into a scratch prefix puts the binaries, the units, the example
# configurations, the DBC and the docs where the units and the README expect them, and
# `systemd-analyze verify` accepts the installed units.
#
# Usage: test_install.sh BUILD_DIR SOURCE_DIR SCRATCH_DIR
#
# systemd-analyze verify needs no running systemd (it loads the units into a private manager
# in test mode, also in a container whose PID 1 is not systemd); it needs the units' targets
# (network.target, multi-user.target) from the systemd package and the ExecStart= binaries,
# which the install provides: the installed units name <prefix>/bin (CMakeLists.txt rewrites
# /usr/bin at install time). A template is verified as an instance (stagectld@xstage.service).
# Without systemd-analyze (no systemd package) the verify step is skipped with a message.
set -uo pipefail
build=$1 src=$2 scratch=$3
prefix=$scratch/prefix
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
rm -rf "$scratch" && mkdir -p "$scratch"

out=$(cmake --install "$build" --prefix "$prefix" 2>&1)
status=$?
if [ "$status" -ne 0 ] || grep -q 'CMake Error' <<<"$out"; then
  echo "$out"
  echo "FAIL: cmake --install exited $status"
  exit 1
fi

# --- Files where they belong. -------------------------------------------------------------
for exe in bin/stagectl bin/stagectld bin/stagectl-emu share/stagectl/tools/dbc-decode; do
  [ -x "$prefix/$exe" ] || fail "$exe: not installed or not executable"
done
for f in lib/systemd/system/stagectld@.service lib/systemd/system/stagectl-emu@.service \
  lib/sysusers.d/stagectl.conf share/stagectl/config/stagectl.dbc \
  share/stagectl/config/three-body.yaml share/stagectl/config/wafer-stage.yaml \
  share/stagectl/config/demo.yaml share/stagectl/config/plant/three-body.yaml \
  share/stagectl/config/profiles/three-body.yaml \
  share/doc/stagectl/README.md share/doc/stagectl/service.md share/doc/stagectl/daemon.md \
  share/doc/stagectl/protocol.md share/doc/stagectl/figures/three-body-error.png \
  share/doc/stagectl/examples/network/80-can.network share/doc/stagectl/examples/network/70-can.link \
  share/doc/stagectl/examples/network/vcan0.netdev share/doc/stagectl/examples/network/81-vcan.network; do
  [ -f "$prefix/$f" ] || fail "$f: not installed"
done
[ ! -e "$prefix/lib/systemd/system/stagectld.service" ] || fail "the single-instance unit is gone"
# Nothing goes to /etc or to networkd's own directory: those are the administrator's.
[ ! -e "$prefix/etc" ] || fail "installed into <prefix>/etc: $(ls -R "$prefix/etc" | head -5)"
[ ! -e "$prefix/lib/systemd/network" ] || fail "networkd files installed where networkd reads them"

# The installed binaries run; the example configurations validate from where they are
# installed (their relative plant and profile paths resolve inside share/stagectl/config).
version=$("$prefix/bin/stagectld" --version 2>&1) || fail "stagectld --version: $version"
for c in three-body wafer-stage demo; do
  out=$("$prefix/bin/stagectl" check-config "$prefix/share/stagectl/config/$c.yaml" 2>&1)
  status=$?
  [ "$status" -eq 0 ] || fail "check-config of the installed $c.yaml: status $status: $out"
done
# The README's service configuration for can0 ("On a real stage") passes check-config, and is
# a service configuration: start.enable command.
readme_config=$scratch/xstage.yaml
awk '/^## On a real stage/{s=1} s&&/^```yaml/{y=1;next} y&&/^```/{exit} y{print}' \
  "$prefix/share/doc/stagectl/README.md" >"$readme_config"
if [ ! -s "$readme_config" ]; then
  fail "README.md: no yaml block in \"On a real stage\""
else
  grep -q 'start: {enable: command}' "$readme_config" || fail "README's config: not start.enable command"
  # 0, or 1 with warnings only (the bus load of CAN FD at 10 kHz, docs/bus.md); 2: errors.
  out=$("$prefix/bin/stagectl" check-config "$readme_config" 2>&1)
  status=$?
  [ "$status" -le 1 ] || fail "check-config of the README's can0 configuration: $status: $out"
fi
# As a Type=notify service (INVOCATION_ID and NOTIFY_SOCKET set, as systemd sets them) stagectld
# refuses start.enable: on_start (exit 2): a restart must come up disabled.
out=$(INVOCATION_ID=0123456789abcdef NOTIFY_SOCKET=/nonexistent timeout 20 "$prefix/bin/stagectld" \
  --config "$prefix/share/stagectl/config/demo.yaml" 2>&1)
status=$?
[ "$status" -eq 2 ] && grep -q 'start.enable: on_start under systemd' <<<"$out" ||
  fail "stagectld with start.enable: on_start under systemd: status $status, $out"
# The installed decoder finds the installed DBC by default (../config/stagectl.dbc).
out=$(echo "(1.0) vcan0 181#E803000000050004" | python3 "$prefix/share/stagectl/tools/dbc-decode" 2>&1)
case $out in *"Position=1e-07 m"*"Sequence=5"*"DriveEnabled=1"*) ;; *) fail "installed dbc-decode: $out" ;; esac

# --- What the installed units name exists in the prefix. ----------------------------------
units=$prefix/lib/systemd/system
for u in "$units"/*.service; do
  name=$(basename "$u")
  # ExecStart=/ExecReload=: the first word of each command line, after the prefixes - @ + !.
  while read -r path; do
    case $path in
      /bin/kill) [ -x "$path" ] || [ -x /usr/bin/kill ] || fail "$name: $path missing" ;;
      "$prefix"/*) [ -x "$path" ] || fail "$name: $path is not an installed executable" ;;
      *) fail "$name: runs $path, outside the install prefix $prefix" ;;
    esac
  done < <(sed -n 's/^Exec[A-Za-z]*=[-@+!:]*\([^ ]*\).*/\1/p' "$u")
  for doc in $(sed -n 's/^Documentation=//p' "$u"); do
    [ -f "${doc#file://}" ] || fail "$name: Documentation= $doc is not installed"
  done
  # No hard-coded interface in the template's settings (comments may show examples).
  if grep -v '^#' "$u" | grep -q 'can0'; then fail "$name: names can0 outside comments"; fi
done
d=$units/stagectld@.service
for want in 'Type=notify' 'WatchdogSec=' 'ExecReload=/bin/kill -HUP $MAINPID' \
  'ExecStart=.* --config /etc/stagectl/%i.yaml' 'LimitRTPRIO=' 'LimitMEMLOCK=infinity' \
  'SystemCallFilter=@system-service' 'MemoryDenyWriteExecute=yes' 'ProtectKernelModules=yes' \
  'ProtectKernelLogs=yes' 'ProtectClock=yes' 'RestrictNamespaces=yes' 'LockPersonality=yes' \
  'RestrictAddressFamilies=AF_CAN AF_UNIX AF_NETLINK' 'OOMScoreAdjust=-1000' \
  'StateDirectory=stagectl' 'RuntimeDirectory=stagectl' 'RestartPreventExitStatus=2 3'; do
  grep -q "^$want" "$d" || fail "stagectld@.service: no line '$want'"
done
grep -q '^RestrictRealtime=' "$d" && fail "stagectld@.service: RestrictRealtime= forbids SCHED_FIFO"

# --- systemd-analyze verify on the installed units. ---------------------------------------
verify() {  # unit_dir unit_name: prints the output; status 1 on an error or a warning
  local out status
  out=$(cd "$1" && SYSTEMD_LOG_COLOR=0 systemd-analyze verify --man=no "$1/$2" 2>&1)
  status=$?
  # verify exits 0 on warnings (an unknown key is "ignoring"); a unit with one is a bug.
  if [ -n "$out" ]; then echo "$out"; return 1; fi
  return $status
}
verified=1
if ! command -v systemd-analyze >/dev/null; then
  verified=0
else
  # verify wants the instance's unit file by name: instances of the templates, side by side.
  work=$scratch/verify
  mkdir -p "$work"
  cp "$units"/*.service "$work/"
  for instance in stagectld@xstage.service stagectl-emu@vcan0.service; do
    out=$(verify "$work" "$instance") || fail "systemd-analyze verify $instance: $out"
  done
  # The check can fail: an unknown key and a missing binary must both be reported.
  bad=$scratch/verify-bad
  mkdir -p "$bad"
  sed 's/^WatchdogSec=/WatchdogSecs=/' "$units/stagectld@.service" >"$bad/stagectld@.service"
  verify "$bad" stagectld@xstage.service >/dev/null && fail "verify accepted an unknown key"
  sed "s|$prefix/bin/stagectld|$prefix/bin/no-such-daemon|" "$units/stagectld@.service" \
    >"$bad/stagectld@.service"
  verify "$bad" stagectld@xstage.service >/dev/null && fail "verify accepted a missing binary"
fi

echo "test_install: $fails failures (prefix $prefix)"
# ctest marks the test skipped on this line (SKIP_REGULAR_EXPRESSION): only when all else passed.
if [ "$verified" -eq 0 ]; then
  if [ "$fails" -eq 0 ]; then
    echo "SKIP: systemd-analyze not installed (Debian package systemd): the units were not verified"
  else
    echo "systemd-analyze not installed: the units were not verified either"
  fi
fi
[ "$fails" -eq 0 ]
