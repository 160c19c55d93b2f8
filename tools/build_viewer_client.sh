#!/usr/bin/env bash
# Build quadrig's patched viser page: src/quadrig/viewer/client/index.html.
#
#   tools/build_viewer_client.sh [PYTHON]      (PYTHON: default .venv/bin/python)
#
# Copies the client source that ships in the installed viser wheel to a temporary
# directory, applies src/quadrig/viewer/client/viser-<version>.patch, installs the
# client's locked npm dependencies (npm ci), type-checks it and builds the single-file
# page with vite, then copies build/index.html into the repository (it is committed,
# so running the viewer needs no Node). Needs npm and network access to the npm
# registry. Without the patch this script rebuilds viser 1.1.1's stock page byte for byte.
#
# viser's client wants Node >= 24: its HTML compressor calls zlib.zstdCompressSync
# (Node >= 22.15). With an older node on PATH, Node 24 comes from the npm registry
# (the `node` package) into the temporary directory.
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
python=${1:-$repo/.venv/bin/python}
out=$repo/src/quadrig/viewer/client
version=$(sed -n 's/^CLIENT_VISER_VERSION = "\(.*\)"$/\1/p' "$repo/src/quadrig/viewer/_client.py")
patch_file=$out/viser-$version.patch
node_version=24.21.0

installed=$("$python" -c 'import viser; print(viser.__version__)')
if [ "$installed" != "$version" ]; then
  echo "build_viewer_client: viser $installed is installed, the patch is for $version" >&2
  exit 2
fi
viser_dir=$("$python" -c 'import os, viser; print(os.path.dirname(viser.__file__))')

work=$(mktemp -d "${TMPDIR:-/tmp}/quadrig-viewer-client.XXXXXX")
trap 'rm -rf "$work"' EXIT
mkdir "$work/viser"
# The client imports ../_assets (the default environment map), so keep viser's layout.
cp -r "$viser_dir/_assets" "$work/viser/_assets"
cp -r "$viser_dir/client" "$work/viser/client"
rm -rf "$work/viser/client/build" "$work/viser/client/node_modules"
cd "$work/viser/client"
patch -p1 --fuzz=0 --no-backup-if-mismatch < "$patch_file"

node=node
if ! node -e 'process.exit(Number(process.versions.node.split(".")[0]) >= 24 ? 0 : 1)' 2>/dev/null; then
  echo "build_viewer_client: node $(node --version 2>/dev/null || echo missing) < 24; using node@$node_version from npm" >&2
  npm install --prefix "$work/node" --no-audit --no-fund --loglevel=error "node@$node_version"
  node=$work/node/node_modules/.bin/node
fi
# viser's package.json asks for node >= 24 (engines); the build itself runs on $node.
npm ci --engine-strict=false --no-audit --no-fund --loglevel=error
"$node" node_modules/typescript/bin/tsc --noEmit
"$node" node_modules/vite/bin/vite.js build --logLevel warn
cp build/index.html "$out/index.html"
echo "build_viewer_client: wrote $out/index.html ($(wc -c < "$out/index.html") bytes) from viser $version + $(basename "$patch_file")"
