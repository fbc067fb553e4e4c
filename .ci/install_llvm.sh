#!/usr/bin/env bash
# Mitsuba's llvm_* variants need libLLVM >= 16 (LLVM 15 aborts the process on
# the first min/max kernel). Install Debian's libllvm19 where we can; without
# it bsl falls back to a scalar variant with one warning.
set -u
for f in /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 /usr/lib/x86_64-linux-gnu/libLLVM-19.so \
         /usr/lib/aarch64-linux-gnu/libLLVM.so.19.1 /usr/lib/llvm-1[6-9]/lib/libLLVM.so*; do
    [ -e "$f" ] && exit 0
done
if command -v apt-get >/dev/null 2>&1; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null && SUDO="sudo -n"
    $SUDO apt-get install -y -q libllvm19 >/dev/null 2>&1 \
      || { $SUDO apt-get update -q >/dev/null 2>&1 && $SUDO apt-get install -y -q libllvm19 >/dev/null 2>&1; } \
      || echo "note: could not install libllvm19; bsl will use a slower scalar Mitsuba variant"
fi
exit 0
