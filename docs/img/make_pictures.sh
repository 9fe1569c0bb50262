#!/usr/bin/env bash
# Regenerates the README's pictures from the shipped diagram (needs Graphviz's dot for the graph).
set -euo pipefail
cd "$(dirname "$0")/../.."
tmp=$(mktemp -d)
graspsim run diagrams/stable_grasp.yaml --out "$tmp/run" --quiet
graspsim report grasp "$tmp/run" --out "$tmp/report" >/dev/null
cp "$tmp/report/topview.png" docs/img/grasp_topview.png
graspsim graph diagrams/stable_grasp.yaml --depth 0 --out docs/img/stable_grasp_graph.svg
rm -rf "$tmp"
