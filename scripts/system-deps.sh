#!/usr/bin/env bash
# Make sure the system libraries physrig needs are present: headless OpenGL (EGL and
# OSMesa, from Mesa), Python's venv, Node.js (the tests' glTF validator, the studio's three.js)
# and Chromium (the browser tests). Installs them with apt-get when missing and
# running as root; otherwise says which Debian/Ubuntu packages to install. Fast when
# everything is there (no apt call).
set -euo pipefail

missing=()
libs=$(ldconfig -p 2>/dev/null || true)   # read once: `ldconfig | grep -q` fails under pipefail
have_lib() { grep -q "$1" <<<"$libs"; }
have_lib 'libEGL\.so\.1'          || missing+=(libegl1)
have_lib 'libEGL_mesa\.so\.0'     || missing+=(libegl-mesa0)
have_lib 'libGL\.so\.1'           || missing+=(libgl1)
have_lib 'libXrender\.so\.1'      || missing+=(libxrender1)
have_lib 'libOSMesa\.so'          || missing+=(libosmesa6)
"${PYTHON:-python3}" -c 'import venv, ensurepip' 2>/dev/null || missing+=(python3-venv)
command -v npm >/dev/null || missing+=(nodejs npm)   # the tests validate GLBs with Khronos' gltf-validator; the studio's three.js
command -v chromium >/dev/null || missing+=(chromium)  # the tests drive the studio and three.js in headless Chromium

[ ${#missing[@]} -eq 0 ] && exit 0

if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  echo "physrig set-up: installing system packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "physrig set-up: missing system packages: ${missing[*]}" >&2
  echo "install them (as root): apt-get install ${missing[*]}" >&2
  exit 1
fi
