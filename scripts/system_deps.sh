#!/usr/bin/env bash
# Checks the Debian packages that off-screen rendering needs (EGL on Mesa) and installs them when we may.
# Prints one clear line and exits non-zero when they are missing and cannot be installed.
set -euo pipefail
need=(libegl1 libgl1-mesa-dri)
missing=()
if command -v dpkg-query >/dev/null 2>&1; then
  for p in "${need[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
else
  # Not a Debian system: trust the dynamic loader instead.
  ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' || missing+=(libEGL)
fi
[ ${#missing[@]} -eq 0 ] && exit 0
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  echo "system_deps: installing ${missing[*]} (off-screen EGL rendering)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
  exit 0
fi
echo "system_deps: missing Debian packages for off-screen rendering; run: sudo apt-get install ${missing[*]}" >&2
exit 1
