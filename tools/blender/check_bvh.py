# Checks that Blender imports one of our motion.bvh files as we mean it.
#
#   blender -b --factory-startup --python-exit-code 2 --python tools/blender/check_bvh.py -- \
#       FILE.bvh EXPECT.json
#
# EXPECT.json (written by the test from our own BVH reader):
#   {"bones": 21,            number of joints (Blender makes one bone per joint, none per End Site)
#    "frames": 10,           number of frames
#    "joint": "left_wrist",  a joint name
#    "frame": 7,             a frame of the file, from 0
#    "position": [x, y, z],  that joint's world position at that frame, metres, Z up
#    "tolerance": 0.001}     allowed distance, metres
#
# Our files are Y up in centimetres, the figure facing +Z with its left towards +X (model/bvh.h).
# The importer's axis settings forward = -Z, up = Y map file (x, y, z) to Blender's (x, -z, y):
# Blender's Z-up world, which is also ours (facing -Y, left +X); scale 0.01 turns centimetres
# into metres. So the expected position is in our world frame as it is.
#
# Exit status: 0 when everything matches, 1 on a mismatch or when the import fails, 2 on a usage
# problem (and, with --python-exit-code 2, on any unexpected Python error).
import json
import math
import sys

import bpy

PREFIX = "check_bvh: "


def fail(message, code=1):
    print(PREFIX + message, flush=True)
    sys.exit(code)


def allow_universal_newline_mode():
    """Lets the BVH importer open files on Python 3.11 and later.

    Blender 3.4's importer opens the file with mode 'rU', which Python 3.11 removed (the 'U' was a
    no-op since Python 3.0); Debian's blender 3.4 runs on the system's Python 3.11, where the
    import then fails with "invalid mode: 'rU'". The importer's module gets an `open` that drops
    the 'U' and otherwise is the built-in one; on a Blender whose importer does not ask for 'U'
    this changes nothing.
    """
    import builtins

    try:
        from io_anim_bvh import import_bvh
    except ImportError:
        return  # the operator below reports the missing add-on

    def open_without_u(file, mode="r", *args, **kwargs):
        if isinstance(mode, str) and "U" in mode:
            mode = mode.replace("U", "") or "r"
        return builtins.open(file, mode, *args, **kwargs)

    import_bvh.open = open_without_u


def main(argv):
    if len(argv) != 2:
        fail("usage: blender -b --factory-startup --python check_bvh.py -- FILE.bvh EXPECT.json",
             2)
    bvh_path, expect_path = argv
    try:
        with open(expect_path, encoding="utf-8") as f:
            expect = json.load(f)
        want_bones = int(expect["bones"])
        want_frames = int(expect["frames"])
        joint = str(expect["joint"])
        frame = int(expect["frame"])
        want = [float(v) for v in expect["position"]]
        tolerance = float(expect.get("tolerance", 0.001))
        if len(want) != 3:
            raise ValueError("position: expected [x, y, z]")
    except (OSError, ValueError, KeyError, TypeError) as e:
        fail(f"{expect_path}: cannot be read as the expectation: {e}", 2)

    # An empty scene, so that the only armature is the imported one.
    bpy.ops.wm.read_factory_settings(use_empty=True)
    allow_universal_newline_mode()
    try:
        result = bpy.ops.import_anim.bvh(
            filepath=bvh_path,
            axis_forward="-Z",
            axis_up="Y",
            global_scale=0.01,
            frame_start=1,
            use_fps_scale=False,
            update_scene_fps=True,
            update_scene_duration=True,
            use_cyclic=False,
            rotate_mode="NATIVE",
        )
    except RuntimeError as e:
        fail(f"{bvh_path}: Blender could not import it: {e}")
    if "FINISHED" not in result:
        fail(f"{bvh_path}: Blender could not import it ({result})")

    armatures = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if len(armatures) != 1:
        fail(f"{bvh_path}: expected one armature, the import made {len(armatures)}")
    arm = armatures[0]
    errors = []

    bones = len(arm.data.bones)
    if bones != want_bones:
        errors.append(f"{bones} bones, expected {want_bones}")

    action = arm.animation_data.action if arm.animation_data else None
    if action is None or len(action.fcurves) == 0:
        frames = 0
    else:
        # The importer keys every channel on every frame of the file.
        frames = max(len(fc.keyframe_points) for fc in action.fcurves)
    if frames != want_frames:
        errors.append(f"{frames} frames, expected {want_frames}")

    if joint not in arm.pose.bones:
        errors.append(f"no bone named '{joint}'")
    elif not 0 <= frame < max(frames, 1):
        errors.append(f"frame {frame} is outside the file's {frames} frames")
    else:
        scene = bpy.context.scene
        scene.frame_set(1 + frame)
        bpy.context.view_layer.update()
        got = arm.matrix_world @ arm.pose.bones[joint].head
        distance = math.dist(got, want)
        where = (f"'{joint}' at frame {frame}: ({got.x:.5f}, {got.y:.5f}, {got.z:.5f}) m, "
                 f"expected ({want[0]:.5f}, {want[1]:.5f}, {want[2]:.5f}) m")
        if not distance <= tolerance:
            errors.append(f"{where}: {distance * 1000:.2f} mm apart (tolerance "
                          f"{tolerance * 1000:.2f} mm)")
        else:
            print(PREFIX + where + f": {distance * 1000:.4f} mm apart", flush=True)

    if errors:
        fail(f"{bvh_path}: " + "; ".join(errors))
    print(PREFIX + f"OK: {bones} bones, {frames} frames", flush=True)
    sys.exit(0)


main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
