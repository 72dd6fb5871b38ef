#!/usr/bin/env bash
# The accuracy benchmark: `mocap run` on captures rendered by `mocap synth`, compared with their
# truth by `mocap eval`, over whole CMU clips. Subjects that are not the template (the MakeHuman
# body, with and without a shape target; the template with a shape far from its defaults),
# 8 views of 1024x1024 with the realistic options, plus four views and one corrupted mask in every
# frame. The tests (tests/recon/track_stage_test.cc) assert the bounds on short clips; this
# reports the full ones. The truth surface of every 5th frame is rendered too, so that eval
# measures the personalised body, posed as tracked, against it (the surf and p95 columns, mm).
#
# Usage: tools/benchmarks/accuracy.sh [OUT]       (default OUT: ${TMPDIR:-/tmp}/mocap_accuracy)
#   MOCAP=build/bin/mocap  MOCAP_SHARED_DATA=../shared/data  CLIPS="12_03 02_02 131_01"
#   SUBJECTS="makehuman makehuman_target template_far"  FRAMES=0 (0: whole clips)
#   REUSE_RESULTS=1: keep the results of cases already evaluated (resume an interrupted run)
#   REUSE_FITS=1: keep each case's body model (body.glb, fit.json) from an earlier run and
#     track again with `mocap run --resume`: a change to tracking measured in a third of the time
#   SEEDS="1 2 3": render every case once per synth seed (other noise, calibration error and
#     masks; the first seed's cases keep their names, the others' end in _sSEED) and also print
#     each case's mean and range over the seeds: one capture's MPJPE moves by millimetres with
#     the noise alone, more than many a change being measured. Default "1"
#   REALISTIC=0: render the captures without the realistic options (exact masks and
#     calibration, no image noise); use another OUT, as a capture rendered with other options is
#     rendered again
# The CMU walks cover 2.7 to 3.9 m: each clip's path is centred on the ring's axis and the ring
# is 5 m in radius (the tests' is 3 m), with a focal length of 700 px so that the subject stands
# as tall in the images as at 3 m with the default 430 px.
# Captures are rendered once and reused; results are written again each run. Prints one row per
# case and writes OUT/summary.json.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
mocap="${MOCAP:-$here/build/bin/mocap}"
data="${MOCAP_SHARED_DATA:-$here/../shared/data}"
out="${1:-${TMPDIR:-/tmp}/mocap_accuracy}"
clips="${CLIPS:-12_03 02_02 131_01}"
subjects="${SUBJECTS:-makehuman makehuman_target template_far}"
frames="${FRAMES:-0}"
seeds="${SEEDS:-1}"
# The realistic options (image noise, lighting drift, shadows, mask noise, calibration error), or
# none with REALISTIC=0: the method's own error, against which the noise's share is measured.
realism=()
if [[ "${REALISTIC:-1}" != 0 ]]; then realism=(--realistic); fi
target="targets/universal-male-young-averagemuscle-minweight.target"

if [[ ! -x "$mocap" ]]; then
  echo "accuracy: $mocap not found; build first (tools/setup.sh)" >&2
  exit 1
fi
for clip in $clips; do
  if [[ ! -f "$data/bvh/cmu/$clip.bvh" ]]; then
    echo "accuracy: $data/bvh/cmu/$clip.bvh is missing (set MOCAP_SHARED_DATA)" >&2
    exit 1
  fi
done
if [[ ! -f "$data/makehuman/base.obj" ]]; then
  echo "accuracy: $data/makehuman/base.obj is missing (set MOCAP_SHARED_DATA)" >&2
  exit 1
fi
mkdir -p "$out"

# The synth options of a subject.
subject_args() {
  case "$1" in
    makehuman) echo "--subject makehuman" ;;
    makehuman_target) echo "--subject makehuman --target $target" ;;
    template_far)
      echo "--subject template --stature 1.62 --shape thigh_girth=1.2 --shape chest_girth=1.15" \
        "--shape upper_arm_length=0.92 --shape shank_length=1.07" ;;
    *) echo "accuracy: unknown subject '$1'" >&2; exit 1 ;;
  esac
}

# render NAME SYNTH_ARGS...: the capture OUT/NAME/capture, once (again when its synth options
# differ from those it was rendered with, OUT/NAME/synth_args).
render() {
  local name="$1"; shift
  local dir="$out/$name/capture"
  local args=(${realism[@]+"${realism[@]}"} --frames "$frames" --truth-mesh-step 5
    --centre-path --radius 5 --focal 700 "$@")
  # Captures of earlier versions of this script have no synth_args; they were all realistic.
  if [[ -f "$dir/truth/joints.json" && ! -f "$out/$name/synth_args" && ${#realism[@]} -gt 0 ]]; then
    echo "${args[*]}" > "$out/$name/synth_args"
  fi
  if [[ ! -f "$dir/truth/joints.json" || ! -d "$dir/truth/meshes" ||
        "$(cat "$out/$name/synth_args" 2>/dev/null)" != "${args[*]}" ]]; then
    rm -rf "$dir"
    mkdir -p "$out/$name"
    echo "== $name: rendering" >&2
    "$mocap" synth --out "$dir" "${args[@]}" \
      > "$out/$name/synth.log" 2>&1 || { cat "$out/$name/synth.log" >&2; exit 1; }
    echo "${args[*]}" > "$out/$name/synth_args"
  fi
}

# evaluate NAME CAPTURE_DIR [RUN_ARGS...]: mocap run, then mocap eval, into OUT/NAME/result.
evaluate() {
  local name="$1" capture="$2"; shift 2
  local result="$out/$name/result"
  if [[ "${REUSE_RESULTS:-0}" == 1 && -f "$result/eval.json" ]]; then return; fi
  local resume=()
  if [[ "${REUSE_FITS:-0}" == 1 && -f "$result/body.glb" && -f "$result/fit.json" ]]; then
    # Everything but the body model goes; the run tracks again from it.
    find "$result" -mindepth 1 -maxdepth 1 ! -name body.glb ! -name fit.json \
      -exec rm -rf {} +
    resume=(--resume)
  else
    rm -rf "$result"
  fi
  echo "== $name: mocap run ${resume[*]}" >&2
  local t0 t1
  t0=$(date +%s.%N)
  "$mocap" run "$capture" --out "$result" "${resume[@]}" "$@" > "$out/$name/run.log" 2>&1 ||
    { tail -20 "$out/$name/run.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  echo "$t0 $t1" > "$out/$name/run_seconds"
  "$mocap" eval --result "$result" --truth "$capture" > "$out/$name/eval.log" 2>&1 ||
    { cat "$out/$name/eval.log" >&2; exit 1; }
}

cases=()
for seed in $seeds; do
  # The first seed's cases keep their plain names (and captures); the others' end in _sSEED.
  suffix=""
  if [[ "$seed" != "${seeds%% *}" ]]; then suffix="_s$seed"; fi
  # (mocap synth's own default seed is 1: its captures' options name no seed.)
  seed_args=()
  if [[ "$seed" != 1 ]]; then seed_args=(--seed "$seed"); fi
  for subject in $subjects; do
    for clip in $clips; do
      name="${subject}_${clip}${suffix}"
      # shellcheck disable=SC2046
      render "$name" $(subject_args "$subject") --bvh "$data/bvh/cmu/$clip.bvh" \
        ${seed_args[@]+"${seed_args[@]}"}
      evaluate "$name" "$out/$name/capture"
      cases+=("$name")
    done
  done
  first_clip="${clips%% *}"
  # Four views (every other camera of the ring), on the first MakeHuman capture.
  if [[ " $subjects " == *" makehuman "* ]]; then
    name="makehuman_${first_clip}_four_views${suffix}"
    mkdir -p "$out/$name"
    evaluate "$name" "$out/makehuman_${first_clip}${suffix}/capture" --cameras 00,02,04,06
    cases+=("$name")
  fi
  # One of the 8 masks grossly wrong in every frame, a different view each frame, with the hull's
  # tolerance k = 1 (with the default k = 0 every frame's hull loses what the bad view erases).
  name="template_far_${first_clip}_corrupted${suffix}"
  # shellcheck disable=SC2046
  render "$name" $(subject_args template_far) --bvh "$data/bvh/cmu/$first_clip.bvh" \
    --corrupt-one-mask ${seed_args[@]+"${seed_args[@]}"}
  evaluate "$name" "$out/$name/capture" --tolerance 1
  cases+=("$name")
done

python3 - "$out" "${cases[@]}" <<'EOF'
import json, re, sys
out, cases = sys.argv[1], sys.argv[2:]
rows = []
print(f"{'case':38s} {'frames':>6s} {'MPJPE':>6s} {'off-free':>8s} {'body-off':>8s} {'PA':>6s} {'worst':>6s} "
      f"{'w-sec':>6s} {'valid':>6s} {'off>100':>7s} {'slide':>6s} {'contacts':>8s} {'stance':>6s} {'surf':>5s} {'p95':>5s} "
      f"{'fps':>5s}")
for name in cases:
    e = json.load(open(f"{out}/{name}/result/eval.json"))
    report = json.load(open(f"{out}/{name}/result/report.json"))
    t0, t1 = map(float, open(f"{out}/{name}/run_seconds").read().split())
    fr = e["frames"]
    row = {
        "case": name,
        "frames": fr["compared"],
        "mpjpe_mm": e["mpjpe_mm"],
        "offset_free_mm": e["mpjpe_offset_removed_mm"],
        "body_offset_free_mm": e.get("mpjpe_body_offset_removed_mm"),
        "pa_mpjpe_mm": e["pa_mpjpe_mm"],
        "worst_frame_mm": e["worst_frame"]["mpjpe_mm"] if isinstance(e["worst_frame"], dict) else None,
        "worst_second_mm": e["worst_second"]["mpjpe_mm"] if e.get("worst_second") else None,
        "valid_share": fr["valid_share"],
        "valid_off_100mm": fr["valid_off"],
        "foot_slide_max_mm": e["foot_sliding"]["max_drift_mm"] if e.get("foot_sliding") else None,
        "contact_frames": e["foot_sliding"]["contact_frames"] if e.get("foot_sliding") else 0,
        "stance_slide_mean_mm": e["stance_sliding"]["mean_drift_mm"] if e.get("stance_sliding") else None,
        "stance_slide_max_mm": e["stance_sliding"]["max_drift_mm"] if e.get("stance_sliding") else None,
        "run_seconds": t1 - t0,
        "frames_per_s": fr["compared"] / (t1 - t0),
        "key_frames": report["track"]["key_frames"],
        "surface_mean_mm": e["surface"]["mean_mm"] if e.get("surface") else None,
        "surface_p95_mm": e["surface"]["p95_mm"] if e.get("surface") else None,
    }
    rows.append(row)
    fmt = lambda v, w, p=1: f"{v:{w}.{p}f}" if v is not None else f"{'-':>{w}s}"
    print(f"{name:38s} {row['frames']:6d} {fmt(row['mpjpe_mm'], 6)} {fmt(row['offset_free_mm'], 8)} "
          f"{fmt(row['body_offset_free_mm'], 8)} "
          f"{fmt(row['pa_mpjpe_mm'], 6)} {fmt(row['worst_frame_mm'], 6)} "
          f"{fmt(row['worst_second_mm'], 6)} "
          f"{100 * row['valid_share']:5.1f}% {row['valid_off_100mm']:7d} "
          f"{fmt(row['foot_slide_max_mm'], 6)} {row['contact_frames']:8d} {fmt(row['stance_slide_mean_mm'], 6)} "
          f"{fmt(row['surface_mean_mm'], 5)} {fmt(row['surface_p95_mm'], 5)} {row['frames_per_s']:5.1f}")
# With several seeds: per case, the MPJPE's mean and range over the seeds' captures.
groups = {}
for row in rows:
    groups.setdefault(re.sub(r"_s[0-9]+$", "", row["case"]), []).append(row)
spread = []
if any(len(g) > 1 for g in groups.values()):
    print(f"\n{'case, over seeds':38s} {'seeds':>6s} {'MPJPE':>6s} {'min':>6s} {'max':>6s} "
          f"{'off-free':>8s}")
    for name, g in groups.items():
        m = [r["mpjpe_mm"] for r in g]
        o = [r["offset_free_mm"] for r in g]
        spread.append({"case": name, "seeds": len(g), "mpjpe_mean_mm": sum(m) / len(m),
                       "mpjpe_min_mm": min(m), "mpjpe_max_mm": max(m),
                       "offset_free_mean_mm": sum(o) / len(o)})
        print(f"{name:38s} {len(g):6d} {sum(m) / len(m):6.1f} {min(m):6.1f} {max(m):6.1f} "
              f"{sum(o) / len(o):8.1f}")
json.dump({"format": "mocap.accuracy/1", "cases": rows, "over_seeds": spread},
          open(f"{out}/summary.json", "w"), indent=1)
print(f"wrote {out}/summary.json")
EOF
