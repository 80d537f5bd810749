#!/usr/bin/env bash
# Fails when code outside the kernels' ISA copies (namespaces
# ss::kernels::isa_avx512 / isa_avx2) contains an instruction that needs more
# than baseline x86-64: VEX/EVEX-encoded (AVX, AVX2, FMA, AVX-512), opmask,
# BMI1/2, LZCNT or MOVBE instructions. Such code would run on every CPU and
# die with SIGILL on one without the extension; the usual way it appears is
# the linker keeping an ISA copy's out-of-line instance of an inline function
# or template shared with baseline code (see kernels/isa_config.h).
#   usage: check_isa_isolation.sh BINARY...
set -euo pipefail
status=0
for bin in "$@"; do
  # objdump -d -C: "<address> <demangled symbol>:" heads each function; an
  # instruction line is "addr:<TAB>bytes<TAB>mnemonic operands".
  report=$(objdump -d -C --no-show-raw-insn "$bin" | awk '
    /^[0-9a-f]+ <.*>:$/ { fn = substr($0, index($0, "<") + 1); sub(/>:$/, "", fn); next }
    /^ *[0-9a-f]+:\t/ {
      split($0, f, "\t"); ins = f[2]; split(ins, w, " "); m = w[1]
      if (m ~ /^(rep|repz|repnz|lock|notrack|bnd|data16|cs|ds)$/) m = w[2]
      bad = (m ~ /^v/ && m !~ /^verr|^verw/) || m ~ /^k(mov|and|or|xor|not|shift|test|unpck|add|ortest)/ ||
            m ~ /^(andn|bextr|blsi|blsmsk|blsr|bzhi|mulx|pdep|pext|rorx|sarx|shlx|shrx|lzcnt|movbe)$/
      if (bad && fn !~ /ss::kernels::isa_(avx512|avx2)::/) {
        if (!(fn in seen)) { seen[fn] = 1; n++; if (n <= 20) print "  " fn ": " ins }
      }
    }
    END { if (n > 20) print "  ... " n - 20 " more functions"; exit n > 0 }') || {
    echo "$bin: AVX/AVX-512/BMI instructions outside the kernels' ISA copies:"
    echo "$report"
    status=1
    continue
  }
  echo "$bin: only the ISA copies use AVX/AVX-512/BMI instructions"
done
exit $status
