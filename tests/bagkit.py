"""Write a small RealSense recording (``.bag``) from synthetic depth frames, for the tests.

A RealSense ``.bag`` is a ROS 1 bag (format 2.0) laid out as librealsense's recorder lays it
out (file version 3): the file version, the device's and each sensor's info, each stream's
info and camera info, the depth sensor's "Depth Units" option, the streams' extrinsics, and
one ``sensor_msgs/Image`` per frame and stream. Open3D's ``RSBagReader`` opens a depth and a
colour stream and aligns depth to colour, so the recording has both, with the same
intrinsics and an identity extrinsic (the alignment then keeps each depth pixel where it
is). Nothing here needs ROS or a camera: the bag's records and the messages' ROS 1
serialisation are written with ``struct``; each message type's MD5 is computed from its
definition as ROS computes it (and checked in the tests against the values ROS publishes).
"""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import numpy as np

# --------------------------------------------------------------------------- message types

DEFS = {
    "std_msgs/Header": "uint32 seq\ntime stamp\nstring frame_id",
    "std_msgs/UInt32": "uint32 data",
    "std_msgs/Float32": "float32 data",
    "std_msgs/String": "string data",
    "diagnostic_msgs/KeyValue": "string key\nstring value",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation",
    "sensor_msgs/RegionOfInterest": "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify",
    "sensor_msgs/Image": "Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
                         "uint8[] data",
    "sensor_msgs/CameraInfo": "Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] D\n"
                              "float64[9] K\nfloat64[9] R\nfloat64[12] P\nuint32 binning_x\nuint32 binning_y\n"
                              "RegionOfInterest roi",
    "realsense_msgs/StreamInfo": "uint32 fps\nstring encoding\nbool is_recommended",
}
_BUILTIN = {"bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32", "float64",
            "string", "time", "duration", "byte", "char"}


def _resolve(pkg: str, t: str) -> str:
    if t == "Header":
        return "std_msgs/Header"
    return t if "/" in t else f"{pkg}/{t}"


def md5sum(name: str) -> str:
    """The MD5 of a message type as ROS computes it (genmsg): its definition with every field
    of a message type replaced by that type's MD5."""
    pkg = name.split("/")[0]
    lines = []
    for line in DEFS[name].splitlines():
        t, field = line.split()
        base = t.split("[")[0]
        if base in _BUILTIN:
            lines.append(f"{t} {field}")
        else:
            lines.append(f"{md5sum(_resolve(pkg, base))} {field}")
    return hashlib.md5("\n".join(lines).encode()).hexdigest()


def _full_definition(name: str) -> str:
    """The message_definition text of a connection (the type and the types it uses)."""
    pkg = name.split("/")[0]
    out, seen = [DEFS[name]], set()
    todo = [name]
    while todo:
        n = todo.pop()
        for line in DEFS[n].splitlines():
            base = line.split()[0].split("[")[0]
            if base not in _BUILTIN:
                dep = _resolve(n.split("/")[0] if n != name else pkg, base)
                if dep not in seen:
                    seen.add(dep)
                    todo.append(dep)
                    out.append("=" * 80 + f"\nMSG: {dep}\n{DEFS[dep]}")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- ROS 1 serialisation


def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _header(seq: int, stamp: float, frame_id: str = "0") -> bytes:
    sec = int(stamp)
    return struct.pack("<III", seq, sec, int(round((stamp - sec) * 1e9))) + _str(frame_id)


def msg_uint32(v: int) -> bytes:
    return struct.pack("<I", v)


def msg_float32(v: float) -> bytes:
    return struct.pack("<f", v)


def msg_string(s: str) -> bytes:
    return _str(s)


def msg_keyvalue(k: str, v: str) -> bytes:
    return _str(k) + _str(v)


def msg_transform() -> bytes:
    return struct.pack("<7d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def msg_stream_info(fps: int, encoding: str) -> bytes:
    return struct.pack("<I", fps) + _str(encoding) + struct.pack("<B", 1)


def msg_camera_info(w: int, h: int, fx: float, fy: float, cx: float, cy: float) -> bytes:
    K = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    R = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    P = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return (_header(0, 0.0) + struct.pack("<II", h, w) + _str("Brown Conrady") + struct.pack("<I", 5)
            + struct.pack("<5d", *([0.0] * 5)) + struct.pack("<9d", *K) + struct.pack("<9d", *R)
            + struct.pack("<12d", *P) + struct.pack("<II", 0, 0) + struct.pack("<IIIIB", 0, 0, 0, 0, 0))


def msg_image(seq: int, stamp: float, img: np.ndarray, encoding: str) -> bytes:
    a = np.ascontiguousarray(img)
    h, w = a.shape[:2]
    step = a.strides[0]
    data = a.tobytes()
    return (_header(seq, stamp) + struct.pack("<II", h, w) + _str(encoding) + struct.pack("<BI", 0, step)
            + struct.pack("<I", len(data)) + data)


# --------------------------------------------------------------------------- the bag


def _field(name: str, value: bytes) -> bytes:
    f = name.encode() + b"=" + value
    return struct.pack("<I", len(f)) + f


def _record(fields: dict, data: bytes) -> bytes:
    h = b"".join(_field(k, v) for k, v in fields.items())
    return struct.pack("<I", len(h)) + h + struct.pack("<I", len(data)) + data


def _time(t: float) -> bytes:
    sec = int(t)
    return struct.pack("<II", sec, int(round((t - sec) * 1e9)))


class BagWriter:
    """A ROS 1 bag (format 2.0), uncompressed, one chunk: :meth:`write` messages, then :meth:`close`."""

    def __init__(self, path):
        self.path = Path(path)
        self.conns: dict = {}  # topic -> (id, type)
        self.messages: list = []  # (conn, time, data)

    def write(self, topic: str, msg_type: str, t: float, data: bytes) -> None:
        if topic not in self.conns:
            self.conns[topic] = (len(self.conns), msg_type)
        self.messages.append((self.conns[topic][0], float(t), data))

    def _conn_record(self, topic: str) -> bytes:
        cid, typ = self.conns[topic]
        hdr = b"".join(_field(k, v.encode()) for k, v in (("topic", topic), ("type", typ), ("md5sum", md5sum(typ)),
                                                         ("message_definition", _full_definition(typ))))
        return _record({"op": b"\x07", "conn": struct.pack("<I", cid), "topic": topic.encode()}, hdr)

    def close(self) -> Path:
        msgs = sorted(self.messages, key=lambda m: m[1])
        chunk = bytearray()
        for topic in self.conns:
            chunk += self._conn_record(topic)
        index: dict = {}
        for cid, t, data in msgs:
            index.setdefault(cid, []).append((t, len(chunk)))
            chunk += _record({"op": b"\x02", "conn": struct.pack("<I", cid), "time": _time(t)}, data)
        magic = b"#ROSBAG V2.0\n"
        header_len = 4096
        chunk_pos = len(magic) + header_len
        chunk_rec = _record({"op": b"\x05", "compression": b"none", "size": struct.pack("<I", len(chunk))}, bytes(chunk))
        idx = b""
        for cid, entries in sorted(index.items()):
            body = b"".join(_time(t) + struct.pack("<I", off) for t, off in entries)
            idx += _record({"op": b"\x04", "ver": struct.pack("<I", 1), "conn": struct.pack("<I", cid),
                            "count": struct.pack("<I", len(entries))}, body)
        index_pos = chunk_pos + len(chunk_rec) + len(idx)
        tail = b"".join(self._conn_record(topic) for topic in self.conns)
        t0, t1 = msgs[0][1], msgs[-1][1]
        counts = b"".join(struct.pack("<II", cid, len(e)) for cid, e in sorted(index.items()))
        tail += _record({"op": b"\x06", "ver": struct.pack("<I", 1), "chunk_pos": struct.pack("<Q", chunk_pos),
                         "start_time": _time(t0), "end_time": _time(t1), "count": struct.pack("<I", len(index))}, counts)
        fields = {"op": b"\x03", "index_pos": struct.pack("<Q", index_pos), "conn_count": struct.pack("<I", len(self.conns)),
                  "chunk_count": struct.pack("<I", 1)}
        h = b"".join(_field(k, v) for k, v in fields.items())
        pad = header_len - (4 + len(h) + 4)
        head = struct.pack("<I", len(h)) + h + struct.pack("<I", pad) + b" " * pad
        self.path.write_bytes(magic + head + chunk_rec + idx + tail)
        return self.path


def write_realsense_bag(path, depth_frames, intrinsics, *, fps: int = 30, depth_units: float = 0.001) -> Path:
    """A RealSense ``.bag`` of (H, W) depth frames [m] (one colour frame each, grey, beside them).

    Args:
        path: the ``.bag`` to write.
        depth_frames: depth images [m], 0 = no measurement.
        intrinsics: a :class:`warpose.camera.Intrinsics` (both streams' camera).
        fps: the streams' rate; depth_units: meters per raw depth unit (0.001: millimetres).
    """
    w, h = intrinsics.width, intrinsics.height
    b = BagWriter(path)
    static = 1e-9  # librealsense writes the static records at ROS's TIME_MIN (0 s 1 ns): 0 is refused
    b.write("/file_version", "std_msgs/UInt32", static, msg_uint32(3))
    for k, v in (("Name", "warpose synthetic camera"), ("Serial Number", "000000000001"),
                 ("Firmware Version", "0.0.0.0"), ("Product Id", "FFFF"), ("Product Line", "D400")):
        b.write("/device_0/info", "diagnostic_msgs/KeyValue", static, msg_keyvalue(k, v))
    streams = (("sensor_0", "Stereo Module", "Depth_0", "mono16"), ("sensor_1", "RGB Camera", "Color_0", "rgb8"))
    for sensor, name, stream, enc in streams:
        b.write(f"/device_0/{sensor}/info", "diagnostic_msgs/KeyValue", static, msg_keyvalue("Name", name))
        b.write(f"/device_0/{sensor}/{stream}/info", "realsense_msgs/StreamInfo", static, msg_stream_info(fps, enc))
        b.write(f"/device_0/{sensor}/{stream}/info/camera_info", "sensor_msgs/CameraInfo", static,
                msg_camera_info(w, h, intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy))
        b.write(f"/device_0/{sensor}/{stream}/tf/0", "geometry_msgs/Transform", static, msg_transform())
    b.write("/device_0/sensor_0/option/Depth Units/value", "std_msgs/Float32", static, msg_float32(depth_units))
    b.write("/device_0/sensor_0/option/Depth Units/description", "std_msgs/String", static,
            msg_string("Number of meters represented by a single depth unit"))
    for i, d in enumerate(depth_frames):
        t = 1.0 + i / fps
        raw = np.clip(np.rint(np.asarray(d, dtype=np.float64) / depth_units), 0, 65535).astype("<u2")
        grey = np.repeat((np.clip(raw / max(int(raw.max()), 1), 0, 1) * 255).astype(np.uint8)[:, :, None], 3, axis=2)
        b.write("/device_0/sensor_0/Depth_0/image/data", "sensor_msgs/Image", t, msg_image(i, t, raw, "mono16"))
        b.write("/device_0/sensor_1/Color_0/image/data", "sensor_msgs/Image", t, msg_image(i, t, grey, "rgb8"))
    return b.close()
