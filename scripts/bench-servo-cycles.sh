#!/usr/bin/env bash
# Instructions and modelled Cortex-M4F cycles of one servo step (Controller::servo_tick + the
# link out as the ESC1 does it, by DMA from the transmit queue; BilateralFollower, Telemetry
# every tick), for 1 and 7 joints, of one Command
# receive, and of one current-loop step, counted on the executed path in QEMU.
#
# Builds firmware/benches-cortex-m/qemu (a mps2-an386 binary that configures a Controller
# through real Hello / Configure / Arm frames, feeds a Command per tick and brackets each
# measured call with marker functions), runs it in qemu-system-arm with one instruction per
# translation block and every executed block logged (-singlestep -d exec,nochain), and
# counts the instructions between each begin marker and the next mark_end, minus the empty
# calibration bracket. The count is exact and deterministic (no clocks, no interrupts).
#
# Cycles: every executed instruction is charged by the Cortex-M4 TRM's timing table
# (conservative end: single load/store 2, LDRD/STRD 3, LDM/STM/PUSH/POP 1+N, VLDR/VSTR 2,
# VPUSH/VPOP 1+N words, VMLA/VFMA-class 3, VDIV/VSQRT 14, SDIV/UDIV 12, MLA/MLS 2, other 1)
# plus 3 cycles of pipeline refill for every taken branch (any instruction after which the
# next executed PC is not the next address, a POP into pc included). Flash wait states are
# not modelled (zero-wait SRAM/ART hits assumed). The lower end is 1 cycle per instruction.
#
# BUDGET_SERVO (default 3000) and BUDGET_CURRENT (default 1000) fail the run when the
# modelled cycles' maximum exceeds them. BUDGET_SERVO applies to the servo runs of
# BUDGET_SERVO_JOINTS joints (default 1: a B-G431B-ESC1 board drives one joint, the issue's
# "servo step"); the 7-joint run is printed for scale, with no budget. Not part of
# scripts/check.sh (needs QEMU, ~1 min).
#
# Usage: scripts/bench-servo-cycles.sh     (needs qemu-system-arm, llvm-objdump, llvm-nm)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
BUDGET_SERVO="${BUDGET_SERVO:-3000}"
BUDGET_CURRENT="${BUDGET_CURRENT:-1000}"
BUDGET_SERVO_JOINTS="${BUDGET_SERVO_JOINTS:-1}"
for tool in qemu-system-arm llvm-objdump llvm-nm; do
  command -v "$tool" >/dev/null || {
    echo "bench-servo-cycles: $tool not found (apt-get install qemu-system-arm llvm)" >&2
    exit 2
  }
done

export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target/cycle-bench}"
(cd "$root/firmware/benches-cortex-m/qemu" && cargo build --quiet --release)
elf="$CARGO_TARGET_DIR/thumbv7em-none-eabihf/release/servo-bench"

work="$(mktemp -d)"
qemu_pid=""
cleanup() {
  if [ -n "$qemu_pid" ]; then kill "$qemu_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT

# Marker addresses, as the trace prints PCs: 8 lower-case hex digits.
declare -A mark
while read -r addr _ name; do
  mark[$name]="$addr"
done < <(llvm-nm "$elf" | awk '$3 ~ /^mark_/ {print $1, $2, $3}')
for name in mark_servo_begin mark_receive_begin mark_current_begin mark_calibrate_begin mark_end; do
  [ -n "${mark[$name]:-}" ] || {
    echo "bench-servo-cycles: $name missing from $elf" >&2
    exit 1
  }
done

# Instruction table: address, size in bytes, fall-through address, cycles when not a taken
# branch, class (ls: a single load/store, which pipelines with a neighbouring one), mnemonic.
llvm-objdump -d "$elf" 2>/dev/null | awk '
  function hex2dec(h,   i, c, v) { v = 0; h = tolower(h)
    for (i = 1; i <= length(h); i++) { c = index("0123456789abcdef", substr(h, i, 1)) - 1; v = v * 16 + c }
    return v }
  function words(ops,   list, n, i, r, w, a, b) { # registers in a {list}, d registers = 2 words
    if (!match(ops, /\{[^}]*\}/)) return 1
    list = substr(ops, RSTART + 1, RLENGTH - 2); n = split(list, r, ","); w = 0
    for (i = 1; i <= n; i++) { gsub(/ /, "", r[i])
      if (r[i] ~ /-/) { split(r[i], a, "-"); b = substr(a[2], 2) - substr(a[1], 2) + 1 } else b = 1
      w += (r[i] ~ /^d/) ? 2 * b : b }
    return w }
  /^ *[0-9a-f]+:\t/ || /^ *[0-9a-f]+: / {
    addr = $1; sub(/:$/, "", addr)
    # Raw bytes (2 or 4, space-separated), then a tab, the mnemonic, a tab, the operands.
    line = $0; sub(/^ *[0-9a-f]+: */, "", line)
    n = split(line, part, "\t"); raw = part[1]; mnem = part[2]; ops = part[3]
    size = split(raw, bytes, " ")
    if (mnem == "") next
    m = mnem; sub(/\.w$|\.n$/, "", m)
    c = 1; cls = "-"
    if (m ~ /^(ldr|str)(b|h|sb|sh|ex|exb|exh|t|bt|ht)?(eq|ne|hs|lo|mi|pl|hi|ls|ge|lt|gt|le|cs|cc|vs|vc)?$/) { c = 2; cls = "ls" }
    if (m ~ /^(ldrd|strd)/) c = 3
    if (m ~ /^(push|pop|ldm|stm|ldmia|stmia|ldmdb|stmdb)/) c = 1 + words(ops)
    if (m ~ /^(vldr|vstr)/) { c = 2; cls = "ls" }
    if (m ~ /^(vpush|vpop|vldm|vstm)/) c = 1 + words(ops)
    if (m ~ /^(vmla|vmls|vnmla|vnmls|vfma|vfms|vfnma|vfnms)/) c = 3
    if (m ~ /^(vdiv|vsqrt)/) c = 14
    if (m ~ /^(sdiv|udiv)/) c = 12
    if (m ~ /^(mla|mls)$/) c = 2
    a = hex2dec(addr)
    printf "%08x %d %08x %d %s %s\n", a, size, a + size, c, cls, m
  }' >"$work/insns"
[ -s "$work/insns" ] || {
  echo "bench-servo-cycles: no disassembly of $elf" >&2
  exit 1
}

# Run: the trace goes through a FIFO into the counter, the semihosting output (which names
# the runs in order) to a file.
mkfifo "$work/trace"
awk -v b_servo="${mark[mark_servo_begin]}" -v b_receive="${mark[mark_receive_begin]}" \
  -v b_current="${mark[mark_current_begin]}" -v b_cal="${mark[mark_calibrate_begin]}" \
  -v e="${mark[mark_end]}" -v profile_file="$work/profile" '
  FNR == NR { next_pc[$1] = $3; cost[$1] = $4; cls[$1] = $5; next }
  /^Trace/ {
    pc = substr($4, 11, 8)
    if (kind != "") {
      # Charge the previous instruction, with a refill if it branched. Slow: TRM worst
      # case (refill 3, no load/store pipelining); fast: refill 1, a load/store right after
      # another one costs 1.
      taken = (pc != next_pc[prev])
      cycles += cost[prev] + (taken ? 3 : 0)
      fast += ((cls[prev] == "ls" && cls[prev2] == "ls") ? 1 : cost[prev]) + (taken ? 1 : 0)
      insns++
      if (kind == "servo") profile[psym]++
    }
    if (pc == e && kind != "") { print kind, insns, cycles, fast; kind = "" }
    else if (pc == b_servo) { kind = "servo"; insns = 0; cycles = 0; fast = 0 }
    else if (pc == b_receive) { kind = "receive"; insns = 0; cycles = 0; fast = 0 }
    else if (pc == b_current) { kind = "current"; insns = 0; cycles = 0; fast = 0 }
    else if (pc == b_cal) { kind = "calibrate"; insns = 0; cycles = 0; fast = 0 }
    prev2 = prev; prev = pc; psym = $5
  }
  END { for (f in profile) print f, profile[f] > profile_file }' "$work/insns" "$work/trace" >"$work/counts" &
counter_pid=$!
qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -display none -monitor none \
  -semihosting-config enable=on,target=native -singlestep -d exec,nochain -D "$work/trace" \
  -kernel "$elf" >"$work/runs" &
qemu_pid=$!
if ! wait "$qemu_pid"; then
  qemu_pid=""
  echo "bench-servo-cycles: the bench binary failed:" >&2
  cat "$work/runs" >&2
  exit 1
fi
qemu_pid=""
wait "$counter_pid"

# Pair the counts with the runs the binary announced, subtract the calibration bracket and
# summarise.
awk -v budget_servo="$BUDGET_SERVO" -v budget_current="$BUDGET_CURRENT" \
  -v budget_servo_joints="$BUDGET_SERVO_JOINTS" '
  function sort(a, n,   i, j, t) { for (i = 2; i <= n; i++) { t = a[i]
      for (j = i - 1; j >= 1 && a[j] > t; j--) a[j + 1] = a[j]; a[j + 1] = t } }
  FNR == NR { k = $1; nk[k]++; ins[k, nk[k]] = $2; cyc[k, nk[k]] = $3; fst[k, nk[k]] = $4; next }
  /^run / {
    kind = $2; split($3, a, "="); joints = a[2]; split($4, b, "="); ticks = b[2]
    runs++; rkind[runs] = kind; rjoints[runs] = joints; rstart[runs] = used[kind] + 1
    used[kind] += ticks; rend[runs] = used[kind]
  }
  END {
    if (nk["calibrate"] == 0) { print "bench-servo-cycles: no calibration bracket" > "/dev/stderr"; exit 1 }
    oi = ins["calibrate", 1]; oc = cyc["calibrate", 1]; of = fst["calibrate", 1]
    for (i = 2; i <= nk["calibrate"]; i++) if (ins["calibrate", i] != oi || cyc["calibrate", i] != oc) {
      print "bench-servo-cycles: calibration brackets differ" > "/dev/stderr"; exit 1 }
    printf "%-8s %6s %4s | %7s %7s %7s | %8s %8s %4s | %8s %8s %4s | %6s %s\n", "step", "joints", "n", \
      "ins_min", "ins_med", "ins_max", "fast_med", "fast_max", "CPI", "slow_med", "slow_max", "CPI", \
      "budget", "verdict (slow max)"
    status = 0
    for (r = 1; r <= runs; r++) {
      k = rkind[r]; if (k == "calibrate") continue
      if (rend[r] > nk[k]) { printf "bench-servo-cycles: %s run %d has %d brackets, want %d\n", k, r, nk[k], rend[r] > "/dev/stderr"; exit 1 }
      n = 0; si = 0; sc = 0; sf = 0
      for (i = rstart[r]; i <= rend[r]; i++) { n++; x[n] = ins[k, i] - oi; y[n] = cyc[k, i] - oc
        z[n] = fst[k, i] - of; si += x[n]; sc += y[n]; sf += z[n] }
      sort(x, n); sort(y, n); sort(z, n)
      budget = (k == "servo" && rjoints[r] == budget_servo_joints) ? budget_servo : (k == "current") ? budget_current : "-"
      verdict = "-"
      if (budget != "-") { verdict = (y[n] <= budget) ? "ok" : "OVER"; if (y[n] > budget) status = 1 }
      printf "%-8s %6d %4d | %7d %7d %7d | %8d %8d %4.2f | %8d %8d %4.2f | %6s %s\n", k, rjoints[r], n, \
        x[1], x[int((n + 1) / 2)], x[n], z[int((n + 1) / 2)], z[n], sf / si, \
        y[int((n + 1) / 2)], y[n], sc / si, budget, verdict
    }
    printf "(marker overhead %d instructions subtracted. ins: executed instructions (= cycles at CPI 1). Cycles by the\n", oi
    printf " Cortex-M4 TRM table, no flash wait states: slow = 3-cycle taken-branch refills, no load/store pipelining;\n"
    printf " fast = 1-cycle refills, neighbouring loads/stores pipelined. At 170 MHz a 1 kHz servo period is 170000 cycles.)\n"
    exit status
  }' "$work/counts" "$work/runs" || status=$?

# Where the servo steps' instructions go (all servo brackets, by the function the executed
# code belongs to after inlining; servo_bench::servo_step is the link out: the queue's
# transmit_consume and transmit_peek).
echo
echo "servo step instructions by function (all measured ticks, 1 and 7 joints):"
total=$(awk '{s += $2} END {print s}' "$work/profile")
sort -k2,2nr "$work/profile" | head -n "${PROFILE_TOP:-12}" | while read -r sym count; do
  printf '  %5.1f %%  %s\n' "$(awk -v c="$count" -v t="$total" 'BEGIN {print 100 * c / t}')" \
    "$(echo "$sym" | llvm-cxxfilt | sed -E 's/::h[0-9a-f]{16}$//; s/^_(\$LT\$)/\1/; s/\$LT\$/</g; s/\$GT\$/>/g;
      s/\$u20\$/ /g; s/\$RF\$/\&/g; s/\.\./::/g')"
done
exit "${status:-0}"
