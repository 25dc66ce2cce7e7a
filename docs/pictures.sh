#!/usr/bin/env bash
# Regenerates the pictures of the README (docs/img/*.png) from the examples, with a release
# build: the Van der Pol GSC controller (thesis sec. 5.5), the kinematic car ROC controller
# (Table 6.2) and the take-over plan (thesis Fig. 3.1); then the web console's screenshots,
# taken by its browser test in headless Chromium (apt install chromium chromium-driver).
# About five minutes on 2 cores after the builds. `BIN=target/debug/reachsynth docs/pictures.sh`
# uses a binary already built instead (the figures do not depend on the profile: no fast-math).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${BIN:-target/release/reachsynth}
[ -n "${BIN:-}" ] || cargo build --release -q
out=docs/img
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$out"

$bin synth examples/problems/vanderpol_gsc.json --out "$tmp/vdp.json"
$bin plot "$tmp/vdp.json" --dims 0,1 --samples 30 --out "$out/vanderpol.png"
$bin plot "$tmp/vdp.json" --over-time 1 --samples 30 --out "$out/vanderpol_x2.png"
$bin plot "$tmp/vdp.json" --input 0 --samples 30 --out "$out/vanderpol_u.png"

$bin synth examples/problems/kinematic_car_roc.json --out "$tmp/car.json"
$bin plot "$tmp/car.json" --dims 2,3 --samples 30 --out "$out/car.png"

$bin library build examples/automaton/takeover_library.json --out "$tmp/takeover.json"
$bin plan examples/automaton/takeover_request.json --library "$tmp/takeover.json" \
  --out "$tmp/plan.json"
for t in "" 6; do
  $bin plot "$tmp/plan.json" --request examples/automaton/takeover_request.json \
    --library "$tmp/takeover.json" ${t:+--time $t} --width 1400 --height 420 \
    --out "$out/takeover${t:+_t$t}.png"
done

# The console: the browser test saves its pages as it checks them.
REACHSYNTH_TEST_SCREENSHOTS="$PWD/$out" cargo test --test suite -- \
  console::the_console_shows_jobs_primitives_libraries_and_plans_in_chromium
# The finished iPGSC chart is the same drawing as the running job's: not in the README.
rm -f "$out/console_trust_region.png"
