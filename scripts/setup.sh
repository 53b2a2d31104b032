#!/usr/bin/env bash
# Fetch the MuJoCo 3.17.0 C library from the `mujoco==3.17.0` wheel on PyPI (the only
# source that works here), unpack libmujoco.so.3.17.0 into third_party/mujoco/lib,
# add the libmujoco.so link and check the library's sha256. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."

VERSION=3.17.0
SHA256=23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad
LIBDIR=third_party/mujoco/lib
LIB=$LIBDIR/libmujoco.so.$VERSION

check() { echo "$SHA256  $1" | sha256sum --check --status; }

if [ -f "$LIB" ] && check "$LIB"; then
  echo "setup: $LIB present, sha256 ok"
else
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  echo "setup: downloading mujoco==$VERSION wheel from PyPI"
  python3 -m pip download --quiet --no-deps --only-binary=:all: \
    --python-version 3.11 --implementation cp --platform manylinux_2_28_x86_64 \
    "mujoco==$VERSION" -d "$tmp"
  whl=$(ls "$tmp"/mujoco-"$VERSION"-*.whl)
  python3 - "$whl" "$tmp" <<'PY'
import sys, zipfile
zipfile.ZipFile(sys.argv[1]).extract("mujoco/libmujoco.so.3.17.0", sys.argv[2])
PY
  if ! check "$tmp/mujoco/libmujoco.so.$VERSION"; then
    echo "setup: sha256 of libmujoco.so.$VERSION does not match the pinned value" >&2
    exit 1
  fi
  mkdir -p "$LIBDIR"
  mv "$tmp/mujoco/libmujoco.so.$VERSION" "$LIB"
  echo "setup: installed $LIB"
fi

# Offscreen rendering (`actor render` and its tests): EGL with Mesa's software
# rasterizer. Installed when missing if we are root on Debian; otherwise named.
GL_PKGS="libegl1 libegl-mesa0 libgl1-mesa-dri"
if command -v dpkg-query >/dev/null 2>&1; then
  missing=""
  for p in $GL_PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
  done
  if [ -n "$missing" ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      echo "setup: installing$missing (offscreen rendering)"
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null
    else
      echo "setup: offscreen rendering needs the Debian packages:$missing (apt-get install$missing, as root)" >&2
    fi
  else
    echo "setup: $GL_PKGS present"
  fi
else
  echo "setup: not Debian: offscreen rendering needs EGL and Mesa's llvmpipe (Debian:$GL_PKGS)" >&2
fi
ln -sfn "libmujoco.so.$VERSION" "$LIBDIR/libmujoco.so"
ln -sfn "libmujoco.so.$VERSION" "$LIBDIR/libmujoco.so.3"
echo "setup: done"
