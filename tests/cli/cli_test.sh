#!/usr/bin/env bash
# End-to-end checks of the `mocap` program: exit codes, outputs and error messages.
#   cli_test.sh MOCAP_BINARY SCRATCH_DIR
set -u
mocap=$1
scratch=$2
rm -rf "$scratch" && mkdir -p "$scratch"
fail=0
check() {  # check NAME CONDITION...
  local name=$1
  shift
  if "$@"; then echo "ok: $name"; else echo "FAILED: $name"; fail=1; fi
}

# A small synthetic capture, checked against its truth by the program itself.
"$mocap" synth --out "$scratch/cap" --frames 2 --cameras 3 --resolution 200 --focal 84 --check \
  > "$scratch/synth.out" 2>&1
check "synth --check exits 0" test $? -eq 0
check "synth --check passes" grep -q "check: PASSED" "$scratch/synth.out"
check "synth writes calibration" test -s "$scratch/cap/intri.yml" -a -s "$scratch/cap/extri.yml"
check "synth writes 3 cameras of images" test "$(ls "$scratch/cap/images" | wc -l)" -eq 3

# Bad options: a clear message and a non-zero exit, nothing written.
"$mocap" synth --out "$scratch/bad" --shape thigh_girth=9 > "$scratch/bad.out" 2>&1
check "bad shape value exits non-zero" test $? -ne 0
check "bad shape value is named" grep -q "thigh_girth" "$scratch/bad.out"
check "bad shape writes nothing" test ! -e "$scratch/bad/images"
"$mocap" synth --out "$scratch/bad" --distortion 1,2 > "$scratch/bad2.out" 2>&1
check "short distortion exits non-zero" test $? -ne 0
check "short distortion says five numbers" grep -q "five numbers" "$scratch/bad2.out"
"$mocap" synth --out "$scratch/bad" --bvh "$scratch/none.bvh" > "$scratch/bad3.out" 2>&1
check "missing BVH exits non-zero" test $? -ne 0
check "missing BVH is named" grep -q "none.bvh" "$scratch/bad3.out"

# convert-calib: the capture's own EasyMocap folder converts to the same cameras.
"$mocap" convert-calib "$scratch/cap" --out "$scratch/conv" > "$scratch/conv.out" 2>&1
check "convert-calib exits 0" test $? -eq 0
check "convert-calib lists 3 cameras" test "$(grep -c '^camera ' "$scratch/conv.out")" -eq 3
"$mocap" convert-calib "$scratch/nothing.toml" --out "$scratch/conv2" > "$scratch/conv2.out" 2>&1
check "convert-calib of a missing file exits non-zero" test $? -ne 0
check "convert-calib names the missing file" grep -q "nothing.toml" "$scratch/conv2.out"

# fit: a small capture of 6 frames in 4 views, two fit frames; the outputs are written.
"$mocap" synth --out "$scratch/fitcap" --frames 6 --cameras 4 --resolution 320 --focal 134 \
  > "$scratch/fitcap.out" 2>&1
check "synth for fit exits 0" test $? -eq 0
"$mocap" fit "$scratch/fitcap" --out "$scratch/fit" --fit-frames 2 --candidate-frames 6 \
  > "$scratch/fit.out" 2>&1
check "fit exits 0" test $? -eq 0
check "fit writes body.glb" test -s "$scratch/fit/body.glb"
check "fit writes body.obj" test -s "$scratch/fit/body.obj"
check "fit writes fit.json with the frames used" grep -q '"frames_used"' "$scratch/fit/fit.json"
check "fit writes overlays" test "$(ls "$scratch/fit/overlays" | wc -l)" -eq 8
# The Khronos validator on body.glb, where node and tools/gltf-validator are installed.
validator="$(dirname "$0")/../../tools/gltf-validator"
if command -v node > /dev/null && test -d "$validator/node_modules/gltf-validator"; then
  node "$validator/validate.mjs" "$scratch/fit/body.glb" > "$scratch/fit_glb.json" 2>&1
  check "fit's body.glb passes the glTF validator" grep -q '"numErrors": 0' "$scratch/fit_glb.json"
else
  echo "skipped: the glTF validator on body.glb (node or tools/gltf-validator not installed)"
fi
"$mocap" fit "$scratch/fitcap" --out "$scratch/fit2" --fit-frames 4 --candidate-frames 2 \
  > "$scratch/fit2.out" 2>&1
check "fit with too few candidates exits non-zero" test $? -ne 0
check "fit names the option" grep -q "candidate_frames" "$scratch/fit2.out"
"$mocap" fit "$scratch/nowhere" --out "$scratch/fit3" > "$scratch/fit3.out" 2>&1
check "fit of a missing capture exits non-zero" test $? -ne 0
check "fit names the missing folder" grep -q "nowhere" "$scratch/fit3.out"

# run: the whole pipeline on the fit's small capture; the result folder is complete, its files
# are read by the tools that read them, and eval compares it with the truth.
"$mocap" run "$scratch/fitcap" --out "$scratch/run" --fit-frames 2 --hulls > "$scratch/run.out" 2>&1
check "run exits 0" test $? -eq 0
for f in body.glb motion.glb motion.bvh joints.json body.obj report.json fit.json; do
  check "run writes $f" test -s "$scratch/run/$f"
done
check "run writes hulls/" test "$(ls "$scratch/run/hulls" | wc -l)" -eq 6
check "run leaves no temporary files" test -z "$(find "$scratch/run" -name '*.tmp*')"
check "joints.json has the format and 6 frames" \
  test "$(python3 -c "import json,sys; j=json.load(open(sys.argv[1])); print(j['format'], len(j['frames']))" "$scratch/run/joints.json")" = "mocap.joints/1 6"
check "motion.bvh has 6 frames" grep -q "^Frames: 6" "$scratch/run/motion.bvh"
if command -v node > /dev/null && test -d "$validator/node_modules/gltf-validator"; then
  for f in body.glb motion.glb; do
    node "$validator/validate.mjs" "$scratch/run/$f" > "$scratch/run_$f.json" 2>&1
    check "run's $f passes the glTF validator" grep -q '"numErrors": 0' "$scratch/run_$f.json"
  done
else
  echo "skipped: the glTF validator on run's .glb files (node or tools/gltf-validator not installed)"
fi
"$mocap" eval --result "$scratch/run" --truth "$scratch/fitcap" > "$scratch/eval.out" 2>&1
check "eval exits 0" test $? -eq 0
check "eval prints MPJPE" grep -q "MPJPE" "$scratch/eval.out"
check "eval writes eval.json" test -s "$scratch/run/eval.json"
check "eval measures the body's surface against the truth's" \
  python3 -c "import json,sys; s=json.load(open(sys.argv[1]))['surface']; sys.exit(0 if 0 < s['mean_mm'] < 50 and s['mean_mm'] <= s['p95_mm'] <= s['max_mm'] else 1)" "$scratch/run/eval.json"
"$mocap" run "$scratch/fitcap" --out "$scratch/run" --fit-frames 2 --resume > "$scratch/run2.out" 2>&1
check "run --resume exits 0" test $? -eq 0
check "run --resume reuses the fit" test "$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['stages_resumed'])" "$scratch/run/report.json")" = "['fit']"
"$mocap" run "$scratch/nowhere" --out "$scratch/run3" > "$scratch/run3.out" 2>&1
check "run of a missing capture exits non-zero" test $? -ne 0
check "run names the missing folder" grep -q "nowhere" "$scratch/run3.out"
"$mocap" run "$scratch/fitcap" --out "$scratch/run4" --lost-iou 0.95 > "$scratch/run4.out" 2>&1
check "run with lost-iou above the re-key threshold exits non-zero" test $? -ne 0
check "run names the option" grep -q "lost_iou" "$scratch/run4.out"
check "run with a bad option writes nothing" test ! -e "$scratch/run4"
"$mocap" run "$scratch/fitcap" --out "$scratch/run5" --contact-iou-drop 1.5 > "$scratch/run5.out" 2>&1
check "run with contact-iou-drop above 1 exits non-zero" test $? -ne 0
check "run names the contact option" grep -q "contact-iou-drop" "$scratch/run5.out"
check "run with a bad contact option writes nothing" test ! -e "$scratch/run5"

exit $fail
