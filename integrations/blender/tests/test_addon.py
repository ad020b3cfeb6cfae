"""Headless test of the Blender add-on with the real `unblock` binary, run either way:

    blender -b --factory-startup --python-exit-code 1 --python integrations/blender/tests/test_addon.py
    python3 integrations/blender/tests/test_addon.py      # Python with the `bpy` wheel (4.2 or newer)

The binary is $UNBLOCK_BIN, else target/release/unblock; the sample is $UNBLOCK_SAMPLE, else
samples/walk.bvh. The add-on is installed as a user installs it, from the zip `unblock
blender-addon` writes: as an extension on 4.2 and later, as a legacy add-on before, into a
temporary folder (the user's own add-ons and preferences are not touched).

The blocking is Rigify's human metarig aimed, at each of the sample's keys, like the sample's body
(its hips placed and turned as the sample's, each mapped bone swung onto the direction of the
sample's bone), keyed with constant interpolation. The test sends it (with a per-key tolerance and
a per-bone one, which unblock's report must show), details it with `detail_now`, loads it back
and checks: the result's frame range and bone set; that the sent file and the result play on the
rig as on Blender's own import of them; then, detailed with `inbetween` (the keys imposed, so that
the heights measure the round trip, not the prior), the hips' world height at every key within
5 cm of the blocking and the feet never more than 4 cm below the blocking's floor. Then auto-load,
send on save, and bad input: each gives a message and changes nothing in the scene. Exits 1 on
the first failure.
"""

import builtins
import contextlib
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time

try:
    import bpy
except ImportError:
    sys.exit("test_addon.py needs Blender's Python: run it with `blender -b --python`, or install the bpy wheel")

import addon_utils
from mathutils import Matrix

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
BINARY = os.environ.get("UNBLOCK_BIN") or os.path.join(REPO, "target", "release", "unblock")
SAMPLE = os.environ.get("UNBLOCK_SAMPLE") or os.path.join(REPO, "samples", "walk.bvh")

HIPS_TOLERANCE_M = 0.05
# 4 cm, not 3: the 20,000-step model's walk puts its lowest toe 2.9-3.8 cm under the keyed floor
# for a few frames of the last step (samples/walk.bvh frames 94-107 of 126), by cleanup and method
# (inbetween -3.6, refine -3.8 at the defaults; root path 2 Hz -2.9). That is the model between the
# keys, not the round trip, which the keys' hips (within 0.1 cm through inbetween) measure.
FLOOR_TOLERANCE_M = 0.04
# The file holds 6 decimals (µm); Blender's F-curves are 32-bit floats.
SAME_POSITION_M = 1e-4

# Metarig bone -> (sample joint, the sample joint its direction points at; None: its End Site).
AIMED = {
    "spine.001": ("abdomen", "chest"),
    "spine.003": ("chest", "neck"),
    "spine.004": ("neck", "head"),
    "spine.006": ("head", None),
}
for side, s in (("L", "l"), ("R", "r")):
    AIMED.update(
        {
            f"thigh.{side}": (f"{s}Thigh", f"{s}Shin"),
            f"shin.{side}": (f"{s}Shin", f"{s}Foot"),
            f"foot.{side}": (f"{s}Foot", None),
            f"shoulder.{side}": (f"{s}Collar", f"{s}Shldr"),
            f"upper_arm.{side}": (f"{s}Shldr", f"{s}ForeArm"),
            f"forearm.{side}": (f"{s}ForeArm", f"{s}Hand"),
            f"hand.{side}": (f"{s}Hand", None),
        }
    )
HIPS = "spine"
FEET = ("foot.L", "foot.R", "toe.L", "toe.R")
# The sample is Y up and faces +Z; the metarig is Z up and faces -Y: (x, y, z) -> (x, -z, y).
SAMPLE_TO_RIG = Matrix(((1, 0, 0), (0, 0, -1), (0, 1, 0)))


class Failed(Exception):
    pass


def check(ok, message):
    if not ok:
        raise Failed(message)
    print("ok:", message)


def unblock(*args):
    run = subprocess.run([BINARY, *args], capture_output=True, text=True)
    if run.returncode != 0:
        raise Failed(f"unblock {' '.join(args)} failed:\n{run.stdout}{run.stderr}")
    return run.stdout


@contextlib.contextmanager
def open_without_u():
    """Debian's Blender 3.4 importer opens files with mode 'rU', which Python 3.11 refuses
    (the same patch as examples/blender_round_trip.py)."""
    real = builtins.open
    builtins.open = lambda file, mode="r", *a, **k: real(file, mode.replace("U", ""), *a, **k)
    try:
        yield
    finally:
        builtins.open = real


def install(zip_path, folder):
    """Installs and enables the add-on from its zip into `folder`; returns its package name."""
    if bpy.app.version >= (4, 2, 0):
        repo = bpy.context.preferences.extensions.repos.new(name="unblock test", module="unblock_test", custom_directory=folder)
        bpy.ops.extensions.package_install_files(filepath=zip_path, repo=repo.module, enable_on_install=True)
        package = f"bl_ext.{repo.module}.unblock_blender"
    else:
        bpy.context.preferences.filepaths.script_directory = folder
        os.makedirs(os.path.join(folder, "addons"), exist_ok=True)
        bpy.utils.refresh_script_paths()
        bpy.ops.preferences.addon_install(filepath=zip_path, target="PREFS")
        bpy.ops.preferences.addon_enable(module="unblock_blender")
        package = "unblock_blender"
    check(hasattr(bpy.ops.unblock, "send") and package in bpy.context.preferences.addons, f"add-on installed from the zip as {package}")
    return package


def stepped_keys(parsed):
    """Frames where the sample's pose changes (frame 0 always): its keys."""
    rows = parsed.frames
    return [0] + [f for f in range(1, len(rows)) if rows[f] != rows[f - 1]]


def rotation_path(pose_bone):
    """The property a bone's rotation is keyed on, by its rotation mode (Rigify's shoulders are YXZ Euler)."""
    return {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(pose_bone.rotation_mode, "rotation_euler")


def make_blocking(addon_bvh, scene):
    """Rigify's human metarig with a stepped action `walk` (the sample's name) holding the
    sample's key poses; returns (armature object, key frames in the scene)."""
    with open(SAMPLE) as f:
        parsed = addon_bvh.parse(f.read(), SAMPLE)
    fps = round(parsed.fps)
    scene.render.fps, scene.render.fps_base = fps, 1.0
    names = [j.name for j in parsed.joints]
    rest = addon_bvh.Bvh(parsed.joints, parsed.frame_time, [[0.0] * parsed.num_channels])
    rest_points = [head.y for _, head in addon_bvh.world_transforms(rest, 0)]
    rest_points += [(r @ j.end + h).y for j, (r, h) in zip(parsed.joints, addon_bvh.world_transforms(rest, 0)) if j.end]

    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    obj = bpy.context.object
    rig_hips = obj.data.bones[HIPS].head_local
    scale = rig_hips.z / (0.0 - min(rest_points))  # metres per sample unit, hips above the sole

    def placed(point):
        return SAMPLE_TO_RIG @ point * scale

    keys = stepped_keys(parsed)
    poses = []
    for k in keys:
        world = addon_bvh.world_transforms(parsed, k)
        at = dict(zip(names, world))
        ends = {j.name: r @ j.end + h for j, (r, h) in zip(parsed.joints, world) if j.end}
        for pb in obj.pose.bones:
            pb.matrix_basis = Matrix.Identity(4)
        bpy.context.view_layer.update()
        hips_turn, hips_at = at["hip"]
        hips = (SAMPLE_TO_RIG @ hips_turn @ SAMPLE_TO_RIG.transposed() @ obj.data.bones[HIPS].matrix_local.to_3x3()).to_4x4()
        hips.translation = placed(hips_at)
        obj.pose.bones[HIPS].matrix = hips
        bpy.context.view_layer.update()
        for bone in obj.data.bones:
            if bone.name not in AIMED:
                continue
            joint, target = AIMED[bone.name]
            direction = (ends[joint] if target is None else at[target][1]) - at[joint][1]
            pb = obj.pose.bones[bone.name]
            now = pb.matrix.copy()
            swing = now.col[1].xyz.rotation_difference(SAMPLE_TO_RIG @ direction).to_matrix()
            aimed = (swing @ now.to_3x3()).to_4x4()
            aimed.translation = now.translation
            pb.matrix = aimed
            bpy.context.view_layer.update()
        # Proportions differ: stand the rig's feet as high above the floor as the sample's.
        sample_sole = min(placed(p).z for n in ("lFoot", "rFoot") for p in (at[n][1], ends[n]))
        rig_sole = min(getattr(obj.pose.bones[b], end).z for b in FEET for end in ("head", "tail"))
        hips = obj.pose.bones[HIPS].matrix.copy()
        hips.translation.z += sample_sole - rig_sole
        obj.pose.bones[HIPS].matrix = hips
        bpy.context.view_layer.update()
        poses.append({pb.name: (pb.location.copy(), getattr(pb, rotation_path(pb)).copy()) for pb in obj.pose.bones})

    frames = [scene.frame_start + k for k in keys]
    for frame, pose in zip(frames, poses):
        for name, (location, rotation) in pose.items():
            pb = obj.pose.bones[name]
            pb.location = location
            setattr(pb, rotation_path(pb), rotation)
            if name == HIPS:
                pb.keyframe_insert("location", frame=frame, group=name)
            pb.keyframe_insert(rotation_path(pb), frame=frame, group=name)
    obj.animation_data.action.name = os.path.splitext(os.path.basename(SAMPLE))[0]
    scene.frame_end = frames[-1]
    return obj, frames


def hips_and_lowest_foot(obj, frame):
    """World height (m) of the hips and of the lowest foot or toe point at `frame`."""
    bpy.context.scene.frame_set(frame)
    world = obj.matrix_world
    feet = [world @ getattr(obj.pose.bones[b], end) for b in FEET for end in ("head", "tail")]
    return (world @ obj.pose.bones[HIPS].head).z, min(p.z for p in feet)


def snapshot():
    """What must not change on bad input: objects, actions, and what each object plays."""
    playing = {o.name: (o.animation_data.action.name if o.animation_data and o.animation_data.action else None) for o in bpy.data.objects}
    return sorted(o.name for o in bpy.data.objects), sorted(a.name for a in bpy.data.actions), playing


def refused(operator, expected, **kwargs):
    """`operator` must fail with a message containing `expected` and leave the scene as it was."""
    before = snapshot()
    try:
        operator(**kwargs)
    except RuntimeError as e:
        message = str(e)
    else:
        raise Failed(f"{operator.idname_py()} should have refused (expected: {expected})")
    check(expected in message, f"{operator.idname_py()} refuses: {message.strip()}")
    check(snapshot() == before, "  ... and the scene is unchanged")


def finish_runs(loop):
    """Pumps the add-on's run timer as Blender's event loop would (none runs here)."""
    check(bpy.app.timers.is_registered(loop.poll_runs), "detail_now returned at once; a timer polls the run")
    deadline = time.time() + 300
    while loop.poll_runs() is not None:
        if time.time() > deadline:
            raise Failed("unblock detail did not finish in 300 s")
        time.sleep(0.1)


def plays_as_imported(obj, path, first_frame, frames, what):
    """At every 10th frame, each bone's head (and each leaf bone's tail) on the user's rig must be
    where Blender's own importer puts it from file `path`."""
    ours = {}
    for f in frames[::10]:
        bpy.context.scene.frame_set(f)
        ours[f] = {pb.name: (pb.head.copy(), pb.tail.copy()) for pb in obj.pose.bones}
    before = set(bpy.data.objects), set(bpy.data.actions), set(bpy.data.armatures)
    with open_without_u():
        bpy.ops.import_anim.bvh(filepath=path, axis_forward="Y", axis_up="Z", frame_start=first_frame, use_fps_scale=False)
    imported = bpy.context.object
    worst = 0.0
    try:
        for f, heads in ours.items():
            bpy.context.scene.frame_set(f)
            for name, (head, tail) in heads.items():
                theirs = imported.pose.bones[name]
                worst = max(worst, (theirs.head - head).length)
                if not obj.data.bones[name].children:
                    worst = max(worst, (theirs.tail - tail).length)
    finally:
        for o in set(bpy.data.objects) - before[0]:
            bpy.data.objects.remove(o)
        for a in set(bpy.data.actions) - before[1]:
            bpy.data.actions.remove(a)
        for a in set(bpy.data.armatures) - before[2]:
            bpy.data.armatures.remove(a)
        bpy.context.view_layer.objects.active = obj
    check(worst < SAME_POSITION_M, f"{what} (worst {worst * 1000:.3f} mm)")


def run(tmp):
    check(os.access(BINARY, os.X_OK), f"unblock binary {BINARY}")
    zip_path = os.path.join(tmp, "unblock_blender.zip")
    unblock("blender-addon", "--out", zip_path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    package = install(zip_path, os.path.join(tmp, "user"))
    addon_bvh = importlib.import_module(package + ".bvh")
    loop = importlib.import_module(package + ".loop")
    handlers = importlib.import_module(package + ".handlers")
    status = importlib.import_module(package + ".status")
    print(f"Blender {bpy.app.version_string}, Python {sys.version.split()[0]}, {BINARY}")

    scene = bpy.context.scene
    s = scene.unblock
    watch = os.path.join(tmp, "watch")
    os.makedirs(watch)

    # Bad input before there is anything to send.
    s.watch_dir = watch
    refused(bpy.ops.unblock.send, "No active object")
    obj, frames = make_blocking(addon_bvh, scene)
    blocking = obj.animation_data.action
    check(s.shot == blocking.name, f"the shot is named after the action: {s.shot}")
    check(len(frames) >= 4, f"blocking {blocking.name}: {len(frames)} keys at frames {frames}")
    for fc in importlib.import_module(package + ".actions").fcurves(obj):
        for point in fc.keyframe_points:
            point.interpolation = "CONSTANT"

    bpy.ops.object.empty_add()
    refused(bpy.ops.unblock.send, "not an armature")
    bpy.data.objects.remove(bpy.context.object)
    bpy.context.view_layer.objects.active = obj
    one_key = bpy.data.actions.new("one_key")
    obj.animation_data.action = one_key
    if "slots" in bpy.types.Action.bl_rna.properties:
        obj.animation_data.action_slot = one_key.slots.new(id_type="OBJECT", name=obj.name)
        bag = one_key.layers.new("Layer").strips.new(type="KEYFRAME").channelbag(obj.animation_data.action_slot, ensure=True)
    else:
        bag = one_key
    bag.fcurves.new('pose.bones["spine"].location', index=0).keyframe_points.insert(1, 0.0)
    refused(bpy.ops.unblock.send, "at least 2")
    obj.animation_data.action = blocking
    if "slots" in bpy.types.Action.bl_rna.properties:
        obj.animation_data.action_slot = blocking.slots[0]
    bpy.data.actions.remove(one_key)
    s.watch_dir = os.path.join(tmp, "missing")
    refused(bpy.ops.unblock.send, "does not exist")
    if os.path.isdir("/proc"):
        s.watch_dir = "/proc"  # not writable, even by root
        refused(bpy.ops.unblock.send, "cannot be written")
    s.watch_dir = watch
    s.binary = os.path.join(tmp, "no-such-unblock")
    refused(bpy.ops.unblock.detail_now, "not found")
    check(not os.path.exists(os.path.join(watch, s.shot + ".bvh")), "a missing binary sends nothing")

    # Per-key and per-bone tolerances.
    bpy.ops.unblock.refresh_keys()
    check([k.frame for k in s.keys] == frames, "the key list holds the action's keyframed frames")
    s.keys[2].use_tolerance, s.keys[2].tolerance = True, 0.9
    for bone in obj.pose.bones if "select" in bpy.types.PoseBone.bl_rna.properties else obj.data.bones:  # 5.0: on PoseBone
        bone.select = bone.name == "thigh.L"
    s.active_key, s.bone_tolerance = 1, 0.97
    bpy.ops.unblock.set_bone_tolerance()

    # Detail: a failing binary first, then the real one.
    s.binary = shutil.which("false") or "/bin/false"
    before = snapshot()
    bpy.ops.unblock.detail_now()
    finish_runs(loop)
    check(status.of(scene).is_error and "failed" in status.of(scene).message, f"a failing binary: {status.of(scene).message}")
    check(snapshot() == before, "  ... and the scene is unchanged")
    s.binary = BINARY
    bpy.ops.unblock.detail_now()
    finish_runs(loop)
    shown = status.of(scene)
    check(not shown.is_error, f"detail_now: {shown.message}")

    paths = loop.paths_for(scene, write=False)
    with open(paths.sidecar) as f:
        sidecar = f.read()
    keys = [f - frames[0] for f in frames]
    check(f"keys = [{', '.join(map(str, keys))}]" in sidecar, "the sidecar's keys are the keyframes as 0-based frames of the file")
    check(f"frame = {keys[1]}\n[key.joints]\n\"thigh.L\" = 0.97" in sidecar, "the selected bone's override is in [key.joints]")
    report = status.report(paths)
    check(abs(report["keys"][1]["tolerance_by_joint"]["thigh.L"] - 0.97) < 1e-3, "unblock read the bone override (thigh.L 0.97)")
    check(abs(report["keys"][2]["tolerance"] - 0.9) < 1e-3, "unblock read the key override (0.9)")

    detailed = obj.animation_data.action
    check(detailed.name == s.shot + ".detailed" and blocking.name in bpy.data.actions, f"{obj.name} plays {detailed.name}; {blocking.name} is kept")
    check(len(bpy.data.objects) == 1, "no new object in the scene")
    check(tuple(detailed.frame_range) == (frames[0], frames[-1]), f"frame range {tuple(detailed.frame_range)}, the blocking's keys")
    keyed = {fc.data_path.split('"')[1] for fc in importlib.import_module(package + ".actions").fcurves(obj)}
    check(keyed == set(obj.data.bones.keys()), f"every one of the {len(keyed)} bones is keyed")
    every_frame = list(range(frames[0], frames[-1] + 1))
    plays_as_imported(obj, paths.result, frames[0], every_frame, "the result plays on the rig as on Blender's import of the file")

    bpy.ops.unblock.show_action(which="BLOCKING")
    plays_as_imported(obj, paths.blocking, frames[0], every_frame, "the sent file plays on Blender's import of it as the blocking does")
    at_keys = [hips_and_lowest_foot(obj, f) for f in frames]
    floor = min(foot for _, foot in at_keys)

    # The keys' heights, through the method that imposes the keys: what they measure is then
    # the add-on's round trip, not the prior's (refine at c = 0.85 moves the standing keys of
    # samples/walk.bvh itself by 5-7 cm: its report's root_height_change_m).
    s.method = "inbetween"
    bpy.ops.unblock.detail_now(wait=True)
    check(status.report(paths)["method"] == "inbetween", "the panel's method reaches unblock (wait=True returns once loaded)")
    changes = [hips_and_lowest_foot(obj, f)[0] - hips for f, (hips, _) in zip(frames, at_keys)]
    print("hips change at the keys (cm):", " ".join(f"{100 * c:+.1f}" for c in changes))
    worst = max(abs(c) for c in changes)
    check(worst <= HIPS_TOLERANCE_M, f"hips' world height at every key within {HIPS_TOLERANCE_M * 100:.0f} cm of the blocking (worst {worst * 100:.1f} cm)")
    lowest = min(hips_and_lowest_foot(obj, f)[1] for f in range(frames[0], frames[-1] + 1))
    check(lowest >= floor - FLOOR_TOLERANCE_M, f"feet at most {FLOOR_TOLERANCE_M * 100:.0f} cm below the blocking's floor ({(lowest - floor) * 100:+.1f} cm)")

    s.method = "refine"
    detailed = obj.animation_data.action

    # Auto-load: a new result on disk is loaded by the timer's next tick.
    s.auto_load = True
    check(bpy.app.timers.is_registered(handlers.auto_load_tick), "auto-load registers its timer")
    check(handlers.auto_load_tick() == handlers.AUTO_LOAD_INTERVAL_S and obj.animation_data.action == detailed, "no change on disk: nothing reloaded")
    detailed["seen"] = True
    time.sleep(0.01)
    copy = paths.result + ".copy"
    shutil.copyfile(paths.result, copy)
    os.replace(copy, paths.result)
    handlers.auto_load_tick()
    check("seen" not in obj.animation_data.action and obj.animation_data.action.name == s.shot + ".detailed", "a changed result is re-loaded")
    s.auto_load = False
    check(handlers.auto_load_tick() is None, "with auto-load off the timer stops")

    # Send on save: refused while the result plays, sent once the blocking plays again.
    s.auto_send = True
    sent_at = os.stat(paths.blocking).st_mtime_ns
    blend = os.path.join(tmp, "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    check("show the blocking action" in status.of(scene).message and os.stat(paths.blocking).st_mtime_ns == sent_at, "save while the result plays: not sent, said why")
    bpy.ops.unblock.show_action(which="BLOCKING")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    check(os.stat(paths.blocking).st_mtime_ns != sent_at and not status.of(scene).is_error, "save sends the shot")
    s.auto_send = False

    # A result whose bones are not the armature's.
    with open(paths.result) as f:
        text = f.read()
    with open(os.path.join(paths.detailed_dir, "renamed.bvh"), "w") as f:
        f.write(text.replace("JOINT thigh.L\n", "JOINT thigh_L\n"))
    s.shot = "renamed"
    refused(bpy.ops.unblock.load_result, "does not match armature")
    check("thigh_L" in status.of(scene).message and status.of(scene).is_error, "the panel names the mismatched bones")

    # A failure the daemon recorded (`unblock watch --once` on a broken sidecar): file, line, message.
    broken = os.path.join(tmp, "broken")
    os.makedirs(broken)
    shutil.copyfile(paths.blocking, os.path.join(broken, "bad.bvh"))
    with open(os.path.join(broken, "bad.toml"), "w") as f:
        f.write("schema = 1\n\n[tolerance]\nposd = 0.9\n")
    subprocess.run([BINARY, "watch", broken, "--once", "--headless"], capture_output=True)
    s.watch_dir, s.shot = broken, "bad"
    refused(bpy.ops.unblock.load_result, "bad.toml:4")
    s.watch_dir, s.shot = watch, ""
    bpy.ops.preferences.addon_disable(module=package)
    check(not hasattr(bpy.types.Scene, "unblock") and not bpy.app.timers.is_registered(loop.poll_runs), "the add-on disables cleanly")


def main():
    tmp = tempfile.mkdtemp(prefix="unblock-blender-test-")
    try:
        run(tmp)
        outcome = 0
    except Failed as e:
        print("FAIL:", e)
        outcome = 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("blender add-on test:", "FAILED" if outcome else "ok", flush=True)
    if not bpy.app.binary_path:
        # The bpy wheels 4.2.0 and 4.2.23 crash in the interpreter's teardown once Rigify has been
        # enabled (exit status 139, with nothing of this add-on loaded); 4.5 and 5.0 do not.
        sys.stderr.flush()
        os._exit(outcome)
    sys.exit(outcome)


if __name__ == "__main__":
    main()
