"""Owns: BVH text for the user's own armature, both ways. `write` samples the armature's evaluated
pose over a frame range; `parse` reads a file; `pose_matrices` turns one of its frames back into
armature-space pose matrices through the armature's rest pose.

The conventions are those of Blender's own BVH exporter (io_anim_bvh/export_bvh.py), which unblock
reads as the "blender" rig (README, "Rigs"): joints are the bones, by name; the file's space is
the armature's space in Blender units (the object's transform is not written); the rest pose is
the armature's rest pose at zero rotation, so OFFSET is a bone's head relative to its parent's
head, and a bone without children ends in an End Site at its tail. With P_j a bone's pose matrix
and R_j its rest matrix (`Bone.matrix_local`, roll included), a joint's world rotation is
G_j = P_j · R_j⁻¹ and its channels hold L_j = G_p⁻¹ · G_j. The root and unconnected bones also
carry position channels: the head's translation in the parent's frame, G_p⁻¹ · (h_j − h_p),
which a reader takes instead of OFFSET (as Blender's importer and unblock's output do).

Loading inverts this exactly: P_j = [G_j · R_j | h_j], so the result plays on the user's rig as
the file plays on a fresh import of it, bone roll and all. Blender's importer is not used: it
makes a new armature, and Debian's Blender 3.4 on Python 3.11 cannot run it (mode 'rU').
"""

import math

from mathutils import Euler, Matrix, Vector


CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}


class BvhError(ValueError):
    """A file that is not a BVH this module can read; the message names the file and line."""


class Joint:
    __slots__ = ("name", "parent", "offset", "channels", "end")

    def __init__(self, name, parent):
        self.name = name
        self.parent = parent  # index into Bvh.joints, -1 for the root
        self.offset = Vector((0.0, 0.0, 0.0))
        self.channels = []  # e.g. ["Xposition", ..., "Zrotation", "Xrotation", "Yrotation"]
        self.end = None  # End Site offset, or None


class Bvh:
    """A parsed file: joints in file order (parents first), frames as rows of channel values."""

    def __init__(self, joints, frame_time, frames):
        self.joints = joints
        self.frame_time = frame_time
        self.frames = frames
        self._first_channel = []
        n = 0
        for j in joints:
            self._first_channel.append(n)
            n += len(j.channels)
        self.num_channels = n

    @property
    def fps(self):
        return 1.0 / self.frame_time

    def parent_names(self):
        """{joint name: parent joint name or None}."""
        return {j.name: (self.joints[j.parent].name if j.parent >= 0 else None) for j in self.joints}


def _hierarchy(arm):
    """The armature's bones, parents first (depth first, in the armature's order)."""
    roots = [b for b in arm.bones if b.parent is None]
    if len(roots) != 1:
        names = ", ".join(b.name for b in roots) or "none"
        raise BvhError(f"armature '{arm.name}' has {len(roots)} root bones ({names}); a BVH file has exactly one")
    order = []
    stack = [roots[0]]
    while stack:
        bone = stack.pop()
        order.append(bone)
        stack.extend(reversed(bone.children))
    for bone in order:
        if not bone.name or any(c.isspace() for c in bone.name):
            raise BvhError(f"bone '{bone.name}' has a space in its name; BVH joint names cannot hold one")
    return order


def _euler_order(pose_bone):
    """Channel order of a bone: its own Euler order, else XYZ (the exporter's rule)."""
    mode = pose_bone.rotation_mode
    return mode if mode in {"XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"} else "XYZ"


def write(obj, scene, frame_start, frame_end):
    """BVH text of armature object `obj` posed at scene frames frame_start..frame_end (inclusive),
    at the scene's frame rate. The scene's current frame is restored afterwards."""
    arm = obj.data
    bones = _hierarchy(arm)
    index = {b.name: i for i, b in enumerate(bones)}
    orders = [_euler_order(obj.pose.bones[b.name]) for b in bones]
    has_position = [b.parent is None or not b.use_connect for b in bones]
    fps = scene.render.fps / scene.render.fps_base

    lines = ["HIERARCHY"]

    def joint(i, depth):
        bone = bones[i]
        pad = "\t" * depth
        offset = bone.head_local - (bone.parent.head_local if bone.parent else Vector())
        lines.append(f"{pad}{'JOINT' if depth else 'ROOT'} {bone.name}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET {offset.x:.6f} {offset.y:.6f} {offset.z:.6f}")
        rotations = " ".join(f"{axis}rotation" for axis in orders[i])
        if has_position[i]:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rotations}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rotations}")
        if bone.children:
            for child in bone.children:
                joint(index[child.name], depth + 1)
        else:
            tail = bone.tail_local - bone.head_local
            lines.append(f"{pad}\tEnd Site")
            lines.append(pad + "\t{")
            lines.append(f"{pad}\t\tOFFSET {tail.x:.6f} {tail.y:.6f} {tail.z:.6f}")
            lines.append(pad + "\t}")
        lines.append(pad + "}")

    joint(0, 0)
    lines.append("MOTION")
    lines.append(f"Frames: {frame_end - frame_start + 1}")
    lines.append(f"Frame Time: {1.0 / fps!r}")

    rest_inv = [b.matrix_local.to_3x3().inverted() for b in bones]
    parents = [index[b.parent.name] if b.parent else -1 for b in bones]
    previous = [Euler((0.0, 0.0, 0.0), order[::-1]) for order in orders]
    current = scene.frame_current
    try:
        for frame in range(frame_start, frame_end + 1):
            scene.frame_set(frame)
            pose = [obj.pose.bones[b.name] for b in bones]
            world = [p.matrix.to_3x3().normalized() @ r for p, r in zip(pose, rest_inv)]
            heads = [p.head.copy() for p in pose]
            row = []
            for i in range(len(bones)):
                p = parents[i]
                parent_inv = world[p].transposed() if p >= 0 else Matrix.Identity(3)
                if has_position[i]:
                    position = parent_inv @ (heads[i] - heads[p]) if p >= 0 else heads[i]
                    row.append(f"{position.x:.6f} {position.y:.6f} {position.z:.6f}")
                # Blender's Euler order names the axes applied first, BVH's the outermost first.
                euler = (parent_inv @ world[i]).to_euler(orders[i][::-1], previous[i])
                previous[i] = euler
                angles = {"X": euler.x, "Y": euler.y, "Z": euler.z}
                row.append(" ".join(f"{math.degrees(angles[axis]):.6f}" for axis in orders[i]))
            lines.append(" ".join(row))
    finally:
        scene.frame_set(current)
    return "\n".join(lines) + "\n"


def parse(text, path):
    """Reads BVH `text` (from `path`, named in errors)."""
    tokens = [(tok, n) for n, line in enumerate(text.splitlines(), 1) for tok in line.split()]
    pos = 0

    def fail(message, at=None):
        line = tokens[min(at if at is not None else pos, len(tokens) - 1)][1] if tokens else 1
        raise BvhError(f"{path}:{line}: {message}")

    def take(literal=None, what=None):
        """The next token; it must be `literal` (any case) when given; `what` names it in errors."""
        nonlocal pos
        if pos >= len(tokens):
            fail(f"file ends early (expected {what or repr(literal)})")
        tok = tokens[pos][0]
        if literal is not None and tok.upper() != literal.upper():
            fail(f"expected '{literal}', found '{tok}'")
        pos += 1
        return tok

    def number():
        tok = take(what="a number")
        try:
            value = float(tok)
        except ValueError:
            fail(f"expected a number, found '{tok}'", pos - 1)
        if not math.isfinite(value):
            fail(f"non-finite value '{tok}'", pos - 1)
        return value

    def vector():
        return Vector((number(), number(), number()))

    joints = []

    def joint_body(parent):
        j = Joint(take(what="a joint name"), parent)
        joints.append(j)
        me = len(joints) - 1
        take("{")
        while True:
            tok = take(what="OFFSET, CHANNELS, JOINT, End Site or }").upper()
            if tok == "OFFSET":
                j.offset = vector()
            elif tok == "CHANNELS":
                count = number()
                if count != int(count) or not 0 <= count <= 6:
                    fail(f"bad channel count {count:g}", pos - 1)
                j.channels = [take(what="a channel name") for _ in range(int(count))]
                for c in j.channels:
                    if c.capitalize() not in CHANNELS:
                        fail(f"unknown channel '{c}'", pos - 1)
                j.channels = [c.capitalize() for c in j.channels]
            elif tok == "JOINT":
                joint_body(me)
            elif tok == "END":
                take("Site")
                take("{")
                take("OFFSET")
                j.end = vector()
                take("}")
            elif tok == "}":
                return
            else:
                fail(f"unexpected '{tokens[pos - 1][0]}'", pos - 1)

    take("HIERARCHY")
    take("ROOT")
    joint_body(-1)
    take("MOTION")
    take("Frames:")
    count = number()
    if count != int(count) or count < 1:
        fail(f"bad frame count {count:g}", pos - 1)
    take("Frame")
    take("Time:")
    frame_time = number()
    if frame_time <= 0:
        fail(f"frame time must be positive, found {frame_time:g}", pos - 1)
    width = sum(len(j.channels) for j in joints)
    frames = [[number() for _ in range(width)] for _ in range(int(count))]
    return Bvh(joints, frame_time, frames)


def world_transforms(bvh, frame):
    """[(world rotation 3x3, head position)] of every joint at `frame`, in the file's space."""
    row = bvh.frames[frame]
    out = []
    for j, first in zip(bvh.joints, bvh._first_channel):
        values = dict(zip(j.channels, row[first:first + len(j.channels)]))
        translation = Vector((values["Xposition"], values["Yposition"], values["Zposition"])) if "Xposition" in values else j.offset
        rotation = Matrix.Identity(3)
        for c in j.channels:
            if c.endswith("rotation"):
                rotation = rotation @ Matrix.Rotation(math.radians(values[c]), 3, c[0])
        if j.parent < 0:
            out.append((rotation, translation.copy()))
        else:
            parent_rotation, parent_head = out[j.parent]
            out.append((parent_rotation @ rotation, parent_head + parent_rotation @ translation))
    return out


def pose_matrices(bvh, frame, rest):
    """{joint name: armature-space pose matrix P_j = [G_j · R_j | h_j]} at `frame`; `rest` maps each
    joint name to its bone's rest matrix (`Bone.matrix_local`)."""
    out = {}
    for j, (rotation, head) in zip(bvh.joints, world_transforms(bvh, frame)):
        matrix = (rotation @ rest[j.name].to_3x3()).to_4x4()
        matrix.translation = head
        out[j.name] = matrix
    return out
