#!/bin/sh
# Debian packages that give the bpy wheel software OpenGL (Mesa llvmpipe) for
# headless drawing and Workbench renders, and Chromium, which the report test renders
# the HTML report in (or the packages named as arguments: make bench PEERS=1 asks for
# Open3D's libusb). Installed when missing and we are root.
set -e
packages="${*:-libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libgl1 libx11-6 libxi6 libxrender1 libxfixes3 libxkbcommon0 libsm6 libxxf86vm1 chromium}"
missing=""
for p in $packages; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "Installing Debian packages:$missing"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null
else
  echo "Missing Debian packages:$missing" >&2
  echo "Install them with: sudo apt-get install$missing" >&2
  if [ -z "$*" ]; then
    echo "(without them the drawing and report tests and the demo pictures cannot run)" >&2
  fi
fi
