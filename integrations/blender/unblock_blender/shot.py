"""Owns: a shot's files in the watch folder, as `unblock watch` lays them out (README, "Watch
folder"): the blocking `WATCH/SHOT.bvh` and its sidecar `WATCH/SHOT.toml` (schema 1, README
"Sidecar"), written atomically (temp file + rename, as src/atomic.rs does), and the results
`WATCH/detailed/SHOT.bvh`, `SHOT.report.json` and `SHOT.error.txt`, read back. No bpy here.
"""

import json
import os
import re
import tempfile

# The defaults and names of unblock's sidecar (src/detail/sidecar.rs, src/model/method.rs);
# tests/blender_addon.rs checks them against the library.
DEFAULT_TOLERANCE_POSED = 0.85
DEFAULT_TOLERANCE_UNPOSED = 0.3
METHODS = ("refine", "no-tolerance", "blend", "softmask", "guidance", "inbetween")

# unblock treats `NAME.detailed.bvh` as one of its outputs and skips it as an input.
RESULT_SUFFIX = ".detailed"


class ShotError(Exception):
    """A shot that cannot be sent or read back; the message says what to fix."""


def safe_name(name):
    """`name` as a file name unblock reads as an input: letters, digits, `-`, `_` and inner
    dots; no `.detailed` suffix."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    while name.endswith(RESULT_SUFFIX):
        name = name[: -len(RESULT_SUFFIX)].rstrip("._")
    return name or "shot"


class Paths:
    """Where a shot's files are: `Paths(watch_dir, shot)`."""

    def __init__(self, watch, shot):
        self.watch = watch
        self.shot = shot
        self.blocking = os.path.join(watch, shot + ".bvh")
        self.sidecar = os.path.join(watch, shot + ".toml")
        out = os.path.join(watch, "detailed")
        self.detailed_dir = out
        self.result = os.path.join(out, shot + ".bvh")
        self.report = os.path.join(out, shot + ".report.json")
        self.error = os.path.join(out, shot + ".error.txt")


def watch_folder(path, write):
    """The absolute watch folder `path`; raises ShotError if it is not set, does not exist, or
    (with `write`) a file cannot be created in it."""
    if not path:
        raise ShotError("Set the watch folder first")
    path = os.path.abspath(path)
    if not os.path.isdir(path):
        raise ShotError(f"Watch folder {path} does not exist")
    if write:
        try:
            fd, probe = tempfile.mkstemp(prefix=".unblock-blender-", suffix=".tmp", dir=path)
            os.close(fd)
            os.remove(probe)
        except OSError as e:
            raise ShotError(f"Watch folder {path} cannot be written: {e.strerror or e}") from e
    return path


def write_atomic(path, text):
    """Writes `text` to `path` through a temporary file beside it (not named *.bvh or *.toml, so
    a watching daemon never reads it half written) and a rename."""
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(prefix=".unblock-blender-", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise


def _toml_string(s):
    """A TOML basic string (JSON's escapes are TOML's, but DEL must be escaped too)."""
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _number(x):
    """A TOML float (never an integer: `1.0`, not `1`), to 4 decimals (a Blender float is 32-bit)."""
    text = f"{x:.4f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def sidecar_text(keys, method, posed, unposed, overrides, comment):
    """The sidecar: `keys` 0-based frames of the written file; `overrides` a list of
    (key frame, tolerance or None, {joint: tolerance}) for `[[key]]` / `[key.joints]`."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [
        "schema = 1",
        "keys = [" + ", ".join(str(k) for k in keys) + "]",
        f"method = {_toml_string(method)}",
        "",
        "[tolerance]",
        f"posed = {_number(posed)}",
        f"unposed = {_number(unposed)}",
    ]
    for frame, tolerance, joints in overrides:
        if tolerance is None and not joints:
            continue
        lines += ["", "[[key]]", f"frame = {frame}"]
        if tolerance is not None:
            lines.append(f"tolerance = {_number(tolerance)}")
        if joints:
            lines.append("[key.joints]")
            lines += [f"{_toml_string(name)} = {_number(c)}" for name, c in sorted(joints.items())]
    return "\n".join(lines) + "\n"


def mtime(path):
    """Modification time of `path` in nanoseconds, or None if it is absent."""
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


def read_report(path):
    """The report as a dict, or None if it is absent or unreadable (a half-finished run)."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def read_error(path):
    """`NAME.error.txt` as {"file", "line", "message"} (src/watch/output.rs writes it: a summary
    line, then one `field: value` a line), or None if it is absent."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError:
        return None
    lines = text.splitlines()
    error = {"file": None, "line": None, "message": lines[0] if lines else ""}
    for line in lines[1:]:
        field, sep, value = line.partition(": ")
        if sep and field in error:
            error[field] = value
    return error


def current_error(paths):
    """The error file's error when it is newer than the result on disk (or there is no result)."""
    error_time = mtime(paths.error)
    if error_time is None:
        return None
    result_time = mtime(paths.result)
    if result_time is not None and result_time > error_time:
        return None
    return read_error(paths.error)


def describe_error(error):
    """`file:line: message` of an error file's error."""
    where = ":".join(str(x) for x in (error["file"], error["line"]) if x)
    return f"{where}: {error['message']}" if where else error["message"]
