"""Round trip through a real DCC: Blender's own BVH exporter and importer around `unblock detail`.

For each sample: Blender imports it and exports it again (its exporter's conventions: position
channels on every joint, its own rest pose), `unblock detail` details that file, and Blender
imports both. At every key the script compares, as Blender shows them, the hips' height and the
body's lowest point of the input and the output, and checks that the structure, frame count,
rate and bone lengths came back unchanged.

    blender -b --python examples/blender_round_trip.py -- target/release/unblock OUT_DIR samples/*.bvh

Exits 1 if a key's hips or lowest point moved more than 10 cm or the structure changed.
Debian's Blender 3.4 opens files with mode 'rU', which Python 3.11 refuses: `open` is patched.
"""

import builtins
import json
import os
import subprocess
import sys

_open = builtins.open


def _open_without_u(file, mode="r", *args, **kwargs):
    return _open(file, mode.replace("U", ""), *args, **kwargs)


builtins.open = _open_without_u

import bpy  # noqa: E402

TOLERANCE_CM = 10.0


def import_bvh(path, z_up=False):
    # Blender's exporter writes its own world axes (Z up); importing such a file back as Z up
    # is what stands it upright again. The sample itself is Y up (the importer's default).
    axes = {"axis_up": "Z", "axis_forward": "Y"} if z_up else {}
    bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=True, update_scene_duration=True, **axes)
    return bpy.context.object


def fresh_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def heights(obj, frame):
    """(hips height, lowest bone end) in Blender's world at a 0-based BVH frame."""
    scene = bpy.context.scene
    scene.frame_set(scene.frame_start + frame)
    world = obj.matrix_world
    root = next(pb for pb in obj.pose.bones if pb.parent is None)
    points = [world @ p for pb in obj.pose.bones for p in (pb.head, pb.tail)]
    return (world @ root.head).z, min(p.z for p in points)


def structure(obj):
    bones = obj.data.bones
    return [(b.name, b.parent.name if b.parent else None, round(b.length, 4)) for b in bones]


def main():
    args = sys.argv[sys.argv.index("--") + 1:]
    unblock, out_dir, samples = args[0], args[1], args[2:]
    os.makedirs(out_dir, exist_ok=True)
    failures = []
    rows = []
    for sample in samples:
        name = os.path.splitext(os.path.basename(sample))[0]
        exported = os.path.join(out_dir, f"{name}.blender.bvh")
        detailed = os.path.join(out_dir, f"{name}.blender.detailed.bvh")
        fresh_scene()
        import_bvh(sample)
        scene = bpy.context.scene
        bpy.ops.export_anim.bvh(filepath=exported, frame_start=scene.frame_start, frame_end=scene.frame_end)
        run = subprocess.run([unblock, "detail", exported, "--out", detailed], capture_output=True, text=True)
        if run.returncode != 0:
            failures.append(f"{name}: unblock detail failed:\n{run.stdout}{run.stderr}")
            continue
        with _open(detailed[:-4] + ".report.json") as f:
            report = json.load(f)

        fresh_scene()
        source = import_bvh(exported, z_up=True)
        source_frames, source_fps = scene_length()
        output = import_bvh(detailed, z_up=True)
        output_frames, output_fps = scene_length()
        if structure(source) != structure(output):
            failures.append(f"{name}: bones or bone lengths differ")
        if (source_frames, source_fps) != (output_frames, output_fps):
            failures.append(f"{name}: {source_frames} frames at {source_fps} fps came back as {output_frames} at {output_fps}")
        hip_moves, low_moves = [], []
        for key in report["keys"]:
            frame = key["authored_frame"]
            hi, li = heights(source, frame)
            ho, lo = heights(output, frame)
            hip_moves.append(ho - hi)
            low_moves.append(lo - li)
            if abs(ho - hi) > TOLERANCE_CM or abs(lo - li) > TOLERANCE_CM:
                failures.append(f"{name} key {frame}: hips {hi:.1f} -> {ho:.1f}, lowest point {li:.1f} -> {lo:.1f} (cm)")
        mean = lambda v: sum(v) / len(v)
        worst = lambda v: max(v, key=abs)
        rows.append((name, len(report["keys"]), mean(hip_moves), worst(hip_moves), mean(low_moves), worst(low_moves)))

    print("\n| sample | keys | hips: mean / worst change (cm) | lowest point: mean / worst change (cm) |")
    print("|---|---|---|---|")
    for name, keys, hm, hw, lm, lw in rows:
        print(f"| {name} | {keys} | {hm:+.1f} / {hw:+.1f} | {lm:+.1f} / {lw:+.1f} |")
    for f in failures:
        print("FAIL", f)
    print("round trip:", "FAILED" if failures else "ok", f"({len(rows)} of {len(samples)} samples measured)")
    sys.exit(1 if failures else 0)


def scene_length():
    scene = bpy.context.scene
    return scene.frame_end - scene.frame_start + 1, round(scene.render.fps / scene.render.fps_base, 3)


main()
