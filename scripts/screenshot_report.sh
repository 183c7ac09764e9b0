#!/usr/bin/env bash
# Render an axial-jax HTML report in headless Chromium and save a screenshot, to check
# by eye that it displays (figures, tables) with nothing loaded from outside the file.
#
#   scripts/screenshot_report.sh REPORT.html SHOT.png [WIDTHxHEIGHT]
#
# Needs Debian's chromium (/usr/bin/chromium, or $CHROMIUM). Default window 1200x2000.
set -euo pipefail
if [ $# -lt 2 ]; then
    echo "usage: $0 REPORT.html SHOT.png [WIDTHxHEIGHT]" >&2
    exit 2
fi
report=$(realpath "$1")
shot=$(realpath -m "$2")
size=${3:-1200x2000}
browser=${CHROMIUM:-/usr/bin/chromium}
[ -f "$report" ] || { echo "$0: no such report: $1" >&2; exit 2; }
[ -x "$browser" ] || { echo "$0: chromium not found at $browser (set CHROMIUM)" >&2; exit 2; }
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
"$browser" --headless --no-sandbox --disable-gpu --disable-background-networking \
    --disable-component-update --disable-sync --no-first-run --user-data-dir="$profile" \
    --screenshot="$shot" --window-size="${size/x/,}" "file://$report" >/dev/null 2>&1
[ -s "$shot" ] || { echo "$0: chromium wrote no screenshot" >&2; exit 1; }
echo "$shot"
