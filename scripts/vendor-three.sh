#!/usr/bin/env bash
# Rebuilds server/ui/three.bundle.js, the web UI's one third-party library: three.js and
# its OrbitControls at the versions server/ui/vendor/package-lock.json pins, bundled and
# minified by esbuild down to what server/ui/vendor/entry.js exports. The bundle is
# committed, so that `cargo build` on a fresh clone needs neither Node.js nor the npm
# registry; run this only to change the versions or the exports.
set -euo pipefail
cd "$(dirname "$0")/../server/ui/vendor"
npm ci --silent
node_modules/.bin/esbuild entry.js --bundle --format=esm --minify --legal-comments=inline \
  --outfile=../three.bundle.js
rm -rf node_modules
