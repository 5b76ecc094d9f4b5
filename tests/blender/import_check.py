"""Imports a .bvh and a .glb written by pianist into Blender and prints what Blender made of
them as one JSON line (prefixed "PIANIST_JSON "), for tests/tests/blender_import.rs to check.

Run: blender -b --factory-startup --python tests/blender/import_check.py -- IN.bvh IN.glb

For each file: the armature's bone names, the number of keyframes of each bone's rotation
curves, and every bone's head in world space (Blender's Z-up frame) at each keyframe.

Two quirks of Debian's blender 3.4 are worked around: its BVH importer opens the file with
mode 'rU', which its Python 3.11 rejects, and its glTF add-on still uses numpy.bool.
"""
import builtins
import json
import sys

_open = builtins.open


def _open_without_u(file, mode="r", *args, **kwargs):
    if isinstance(mode, str) and "U" in mode:
        mode = mode.replace("U", "") or "r"
    return _open(file, mode, *args, **kwargs)


builtins.open = _open_without_u

import numpy  # noqa: E402

if not hasattr(numpy, "bool"):
    numpy.bool = bool

import addon_utils  # noqa: E402
import bpy  # noqa: E402


def fresh_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for module in ("io_anim_bvh", "io_scene_gltf2"):
        addon_utils.enable(module, default_set=True)
    bpy.context.scene.render.fps = 30
    bpy.context.scene.render.fps_base = 1.0


def describe_armature():
    armatures = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if len(armatures) != 1:
        return {"error": "expected one armature, found %d" % len(armatures)}
    arm = armatures[0]
    action = arm.animation_data.action if arm.animation_data else None
    keyframes = {}
    frames = set()
    if action is not None:
        for fc in action.fcurves:
            path = fc.data_path
            if not path.startswith('pose.bones["') or "rotation" not in path:
                continue
            bone = path[len('pose.bones["'):path.index('"]')]
            keyframes[bone] = max(keyframes.get(bone, 0), len(fc.keyframe_points))
            frames.update(kp.co.x for kp in fc.keyframe_points)
    scene = bpy.context.scene
    positions = []
    for frame in sorted(frames):
        whole = int(frame)
        scene.frame_set(whole, subframe=frame - whole)
        positions.append(
            {pb.name: list(arm.matrix_world @ pb.head) for pb in arm.pose.bones}
        )
    return {
        "armature": arm.name,
        "bones": [b.name for b in arm.data.bones],
        "keyframes": keyframes,
        "frames": sorted(frames),
        "positions": positions,
    }


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    bvh_path, glb_path = argv[0], argv[1]
    result = {}

    fresh_scene()
    bpy.ops.import_anim.bvh(filepath=bvh_path, update_scene_fps=True, update_scene_duration=True)
    result["bvh"] = describe_armature()

    fresh_scene()
    bpy.ops.import_scene.gltf(filepath=glb_path)
    result["glb"] = describe_armature()

    print("PIANIST_JSON " + json.dumps(result))


try:
    main()
except Exception as error:  # report, so the Rust test shows the reason
    import traceback

    traceback.print_exc()
    print("PIANIST_JSON " + json.dumps({"error": repr(error)}))
