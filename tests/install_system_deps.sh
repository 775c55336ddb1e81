#!/usr/bin/env bash
# System packages the viewer screenshot tests use: a Vulkan software driver for Rerun's native
# viewer, Debian's chromium and playwright-core for its web viewer; and the mcap library's
# TypeScript readers with Foxglove's protobuf decoding (tests/test_integrity.py). Installed when
# running as root with apt-get (CI, fresh machines); elsewhere it says what is missing and the
# tests that need it are skipped (they fail in CI).
set -u
here="$(cd "$(dirname "$0")" && pwd)"
missing=()
for pkg in mesa-vulkan-drivers libvulkan1 chromium; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing system packages for the viewer tests: ${missing[*]}"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null \
      || echo "warning: apt-get could not install ${missing[*]}; viewer screenshot tests will not run"
  else
    echo "note: ${missing[*]} not installed (needs root); viewer screenshot tests will be skipped"
  fi
fi
# the Node clients of tests/web/package.json: playwright-core, the mcap library's TypeScript readers
if [ ! -d "$here/web/node_modules/playwright-core" ] || [ ! -d "$here/web/node_modules/@mcap/support" ]; then
  if command -v npm >/dev/null 2>&1; then
    (cd "$here/web" && npm install --no-audit --no-fund --silent >/dev/null 2>&1) \
      || echo "warning: npm install in tests/web failed; the web viewer and TypeScript reader tests will not run"
  else
    echo "note: npm not found; the web viewer and TypeScript reader tests will be skipped"
  fi
fi
exit 0
