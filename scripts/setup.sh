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
ln -sfn "libmujoco.so.$VERSION" "$LIBDIR/libmujoco.so"
ln -sfn "libmujoco.so.$VERSION" "$LIBDIR/libmujoco.so.3"
echo "setup: done"
