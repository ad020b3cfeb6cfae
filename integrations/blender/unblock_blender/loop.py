"""Owns: the loop itself, as plain functions that the operators, the save handler and the
auto-load timer all call. `send` writes an armature's blocking into the watch folder;
`load_result` reads the detailed BVH back onto the same armature as a new action `SHOT.detailed`;
`start_detail` sends, runs `unblock detail` on the sent shot in a subprocess that a timer polls
(Blender's UI keeps running), and loads when it ends.

Every check runs before anything changes: bad input raises `ShotError` and leaves the scene as it
was. A new run for a scene supersedes the one still going (it is stopped), as a new save does in
`unblock watch`.
"""

import os
import subprocess
import tempfile
import time

import bpy

from . import actions, bvh, settings, shot, status
from .shot import ShotError

# How often a running `unblock detail` is checked (seconds).
RUN_POLL_S = 0.2


def require_armature(obj):
    """`obj` if it is an armature; else a ShotError saying what is selected instead."""
    if obj is None:
        raise ShotError("No active object: select the armature to send")
    if obj.type != "ARMATURE":
        raise ShotError(f"The active object '{obj.name}' is a {obj.type.lower()}, not an armature")
    return obj


def paths_for(scene, write):
    """The shot's files; the watch folder must exist (and, with `write`, be writable)."""
    s = scene.unblock
    watch = shot.watch_folder(bpy.path.abspath(s.watch_dir), write)
    if not s.shot:
        raise ShotError("Set the shot name (the armature has no action to name it after)")
    return shot.Paths(watch, s.shot)


def _sync_keys(s, frames):
    """Makes the panel's key list the action's key frames, keeping the overrides of the frames
    that are still keys."""
    if [k.frame for k in s.keys] == frames:
        return
    kept = {k.frame: (k.use_tolerance, k.tolerance, [(j.name, j.tolerance) for j in k.joints]) for k in s.keys}
    s.keys.clear()
    for frame in frames:
        item = s.keys.add()
        item.frame = frame
        if frame in kept:
            item.use_tolerance, item.tolerance, joints = kept[frame]
            for name, tolerance in joints:
                joint = item.joints.add()
                joint.name, joint.tolerance = name, tolerance
    s.active_key = min(s.active_key, len(frames) - 1)


def _playing_blocking(obj):
    """The blocking action armature `obj` plays; a ShotError when it plays none, or its result."""
    require_armature(obj)
    action = actions.playing(obj)
    if action is None:
        raise ShotError(f"Armature '{obj.name}' has no action")
    if settings.BLOCKING_OF_RESULT in action:
        raise ShotError(f"'{obj.name}' plays the detailed result '{action.name}': show the blocking action first")
    return action


def refresh_keys(scene, obj):
    """Fills the panel's key list from `obj`'s blocking action; returns the key frames."""
    _playing_blocking(obj)
    frames = actions.key_frames(obj)
    _sync_keys(scene.unblock, frames)
    return frames


def send(scene, obj):
    """Writes `obj`'s blocking as `WATCH/SHOT.bvh` (scene frames first key..last key) and its
    sidecar `WATCH/SHOT.toml` (those keys, the panel's tolerances and method); returns the paths."""
    s = scene.unblock
    action = _playing_blocking(obj)
    frames = actions.key_frames(obj)
    if len(frames) < 2:
        raise ShotError(f"Action '{action.name}' has {len(frames)} key{'s' if len(frames) != 1 else ''}: unblock needs at least 2")
    paths = paths_for(scene, write=True)
    try:
        text = bvh.write(obj, scene, frames[0], frames[-1])
    except bvh.BvhError as e:
        raise ShotError(str(e)) from e

    _sync_keys(s, frames)
    bones = obj.data.bones
    overrides = [
        (k.frame - frames[0], k.tolerance if k.use_tolerance else None, {j.name: j.tolerance for j in k.joints if j.name in bones})
        for k in s.keys
    ]
    comment = f"Written by the unblock Blender add-on: action '{action.name}' of '{obj.name}', scene frames {frames[0]}-{frames[-1]}.\nSent again on every send: edit the panel, not this file."
    sidecar = shot.sidecar_text(
        [f - frames[0] for f in frames], s.method, s.tolerance_posed, s.tolerance_unposed, overrides, comment
    )
    # The sidecar first: a daemon reading the new BVH then finds its sidecar already in place.
    shot.write_atomic(paths.sidecar, sidecar)
    shot.write_atomic(paths.blocking, text)
    if s.armature != obj:
        s.armature = obj
    if s.sent_frame_start != frames[0]:
        s.sent_frame_start = frames[0]
    status.say(scene, f"Sent {paths.shot}: {len(frames)} keys, frames {frames[0]}-{frames[-1]}")
    return paths


def _check_bones(parsed, path, obj):
    in_file = parsed.parent_names()
    in_rig = {b.name: (b.parent.name if b.parent else None) for b in obj.data.bones}
    if in_file == in_rig:
        return

    def some(names):
        names = sorted(names)
        return ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")

    problems = []
    missing = in_rig.keys() - in_file.keys()
    extra = in_file.keys() - in_rig.keys()
    moved = [n for n in in_rig.keys() & in_file.keys() if in_rig[n] != in_file[n]]
    if missing:
        problems.append(f"no joint for bone(s) {some(missing)}")
    if extra:
        problems.append(f"joint(s) {some(extra)} not in the armature")
    if moved:
        problems.append(f"other parents for {some(moved)}")
    raise ShotError(f"{path} does not match armature '{obj.name}': {'; '.join(problems)}")


def _detailed_action(parsed, obj, first_frame, frames_per_bvh_frame, name):
    """A new action holding `parsed` on `obj`'s bones: rotations for every bone (in its own
    rotation mode), locations for the root and unconnected bones; returns (action, slot)."""
    bones = list(obj.data.bones)
    rest = {b.name: b.matrix_local for b in bones}
    modes = {b.name: obj.pose.bones[b.name].rotation_mode for b in bones}
    located = {b.name for b in bones if b.parent is None or not b.use_connect}
    locations = {n: [] for n in located}
    rotations = {b.name: [] for b in bones}
    for i in range(len(parsed.frames)):
        pose = bvh.pose_matrices(parsed, i, rest)
        for b in bones:
            if b.parent is None:
                basis = b.convert_local_to_pose(pose[b.name], b.matrix_local, invert=True)
            else:
                p = b.parent
                basis = b.convert_local_to_pose(
                    pose[b.name], b.matrix_local, parent_matrix=pose[p.name], parent_matrix_local=p.matrix_local, invert=True
                )
            if b.name in located:
                locations[b.name].append(basis.to_translation())
            previous = rotations[b.name][-1] if rotations[b.name] else None
            rotations[b.name].append(_rotation(basis, modes[b.name], previous))

    # At the scene's own rate (the file's Frame Time rounded) the keys land on whole frames.
    if abs(frames_per_bvh_frame - 1.0) < 1e-5:
        frames_per_bvh_frame = 1.0
    frames = [first_frame + i * frames_per_bvh_frame for i in range(len(parsed.frames))]
    action, channels, slot = actions.new_action(name, obj)
    try:
        for b in bones:
            base = f'pose.bones["{bpy.utils.escape_identifier(b.name)}"]'
            if b.name in located:
                for axis in range(3):
                    actions.add_curve(channels, base + ".location", axis, b.name, frames, [v[axis] for v in locations[b.name]])
            values = rotations[b.name]
            path = base + "." + _ROTATION_PATH.get(modes[b.name], "rotation_euler")
            for axis in range(len(values[0])):
                actions.add_curve(channels, path, axis, b.name, frames, [v[axis] for v in values])
    except BaseException:
        bpy.data.actions.remove(action)
        raise
    return action, slot


_ROTATION_PATH = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


def _rotation(basis, mode, previous):
    """The rotation of matrix `basis` as a bone in `mode` keys it, continuous with `previous`."""
    if mode == "QUATERNION":
        q = basis.to_quaternion()
        if previous is not None:
            q.make_compatible(previous)
        return q
    if mode == "AXIS_ANGLE":
        axis, angle = basis.to_quaternion().to_axis_angle()
        return (angle, axis.x, axis.y, axis.z)
    return basis.to_euler(mode, previous) if previous is not None else basis.to_euler(mode)


def load_result(scene, obj, paths=None):
    """Reads `WATCH/detailed/SHOT.bvh` onto armature `obj` as the action `SHOT.detailed` (made
    anew, replacing an older one), and makes `obj` play it; the blocking action is kept."""
    require_armature(obj)
    s = scene.unblock
    paths = paths or paths_for(scene, write=False)
    error = shot.current_error(paths)
    if error is not None:
        raise ShotError(f"unblock could not detail {paths.shot}: {shot.describe_error(error)}")
    if not os.path.isfile(paths.result):
        raise ShotError(f"No result yet at {paths.result}: Detail now, or run `unblock watch` on the watch folder")
    try:
        with open(paths.result, encoding="utf-8") as f:
            parsed = bvh.parse(f.read(), paths.result)
    except (OSError, UnicodeDecodeError) as e:
        raise ShotError(f"Cannot read {paths.result}: {e}") from e
    except bvh.BvhError as e:
        raise ShotError(str(e)) from e
    _check_bones(parsed, paths.result, obj)

    blocking = settings.blocking_action(obj)
    if s.armature == obj:
        first_frame = s.sent_frame_start
    else:
        first_frame = round(blocking.frame_range[0]) if blocking is not None else scene.frame_start
    scene_fps = scene.render.fps / scene.render.fps_base
    name = paths.shot + shot.RESULT_SUFFIX
    action, slot = _detailed_action(parsed, obj, first_frame, scene_fps / parsed.fps, name)

    older = bpy.data.actions.get(name)
    if older is not None and older != action:
        older.user_remap(action)
        bpy.data.actions.remove(older)
    action.name = name
    action[settings.BLOCKING_OF_RESULT] = blocking.name if blocking is not None else ""
    if blocking is not None:
        blocking.use_fake_user = True  # kept in the .blend while the result plays
    actions.assign(obj, action, slot)
    report = status.report(paths)
    keys = f", {len(report['keys'])} keys" if report else ""
    status.say(scene, f"Loaded {action.name} onto '{obj.name}': {len(parsed.frames)} frames{keys}")
    return action


class Run:
    """`unblock detail` running on one scene's shot."""

    def __init__(self, scene, obj, paths, process, log):
        self.scene = scene.name_full
        self.armature = obj.name_full
        self.paths = paths
        self.process = process
        self.log = log

    def output(self):
        self.log.seek(0)
        return self.log.read().decode("utf-8", "replace")

    def stop(self):
        if self.process.poll() is None:
            self.process.terminate()
            self.process.wait()
        self.log.close()


_runs = {}  # scene name -> Run


def running(scene):
    return scene.name_full in _runs


def start_detail(context, scene, obj):
    """Sends `obj`'s blocking, then starts `unblock detail WATCH/SHOT.bvh --out
    WATCH/detailed/SHOT.bvh`; the result is loaded when it ends (`poll_runs`)."""
    binary = settings.binary(context, scene)
    paths = send(scene, obj)
    previous = _runs.pop(scene.name_full, None)
    if previous is not None:
        previous.stop()
    log = tempfile.TemporaryFile()
    try:
        process = subprocess.Popen(
            [binary, "detail", paths.blocking, "--out", paths.result], stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT
        )
    except OSError as e:
        log.close()
        raise ShotError(f"Cannot run {binary}: {e}") from e
    _runs[scene.name_full] = Run(scene, obj, paths, process, log)
    status.set_running(scene, True)
    status.say(scene, f"Detailing {paths.shot}...")
    if not bpy.app.timers.is_registered(poll_runs):
        bpy.app.timers.register(poll_runs, first_interval=RUN_POLL_S)


def poll_runs():
    """Timer: finishes the runs that have ended; the next interval, or None once none is left."""
    for name, run in list(_runs.items()):
        if run.process.poll() is not None:
            del _runs[name]
            _finish(run)
    return RUN_POLL_S if _runs else None


def wait(scene):
    """Blocks until the scene's run has ended and its result is loaded (for scripts)."""
    while running(scene):
        time.sleep(RUN_POLL_S / 4)
        poll_runs()


def _finish(run):
    scene = bpy.data.scenes.get(run.scene)
    output = run.output()
    run.stop()
    if scene is None:
        return
    status.set_running(scene, False)
    if run.process.returncode != 0:
        errors = [line[len("error: "):] for line in output.splitlines() if line.startswith("error: ")]
        message = errors[0] if errors else (output.strip().splitlines() or [f"exit status {run.process.returncode}"])[-1]
        status.say(scene, f"unblock detail failed: {message}", is_error=True)
        return
    try:
        load_result(scene, bpy.data.objects.get(run.armature), run.paths)
    except ShotError as e:
        status.say(scene, str(e), is_error=True)


def stop_all():
    for run in _runs.values():
        run.stop()
    _runs.clear()
