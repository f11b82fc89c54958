"""An uploaded bag onto disk: a zip of a bag folder (extracted within limits), or a bare
``.mcap`` / ``.db3`` file (rosbags reads either straight from the file).

Zips are checked before anything is written: at most ``max_members`` members, at most
``max_unpacked_bytes`` uncompressed in all (declared sizes, and counted again while
extracting, so a member that lies about its size stops there): 413 above either. A member
whose name is absolute, climbs out with ``..``, or is a link, and an encrypted member, are
refused (422) before extraction.
"""

from __future__ import annotations

import io
import stat
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from studyapp.bags.messages import BagError
from studyapp.errors import TooLarge

BAG_FILES = (".mcap", ".db3")
_CHUNK = 1 << 16


@dataclass(frozen=True)
class UnpackLimits:
    """Limits on a zipped upload (``Settings.bag_max_unpacked_bytes``,
    ``Settings.bag_max_members``)."""

    max_unpacked_bytes: int = 512 * 1024 * 1024
    max_members: int = 64

    def __post_init__(self) -> None:
        if self.max_unpacked_bytes < 1 or self.max_members < 1:
            raise ValueError("bag unpack limits must be positive")


def _safe_name(name: str, info: zipfile.ZipInfo) -> PurePosixPath:
    p = PurePosixPath(info.filename.replace("\\", "/"))
    mode = info.external_attr >> 16
    if p.is_absolute() or ".." in p.parts or (p.parts and ":" in p.parts[0]):
        raise BagError(f"{name}: zip member {info.filename!r} points outside the bag folder")
    if stat.S_ISLNK(mode):
        raise BagError(f"{name}: zip member {info.filename!r} is a link")
    if info.flag_bits & 0x1:
        raise BagError(f"{name}: zip member {info.filename!r} is encrypted")
    return p


def _extract(name: str, z: zipfile.ZipFile, into: Path, limits: UnpackLimits) -> None:
    infos = z.infolist()
    if len(infos) > limits.max_members:
        raise TooLarge(f"{name}: the zip has {len(infos)} members, at most "
                       f"{limits.max_members} are accepted")
    declared = sum(i.file_size for i in infos)
    if declared > limits.max_unpacked_bytes:
        raise TooLarge(f"{name}: the zip unpacks to {declared} bytes, at most "
                       f"{limits.max_unpacked_bytes} are accepted")
    paths = [(_safe_name(name, i), i) for i in infos]
    written = 0
    for rel, info in paths:
        target = into.joinpath(*rel.parts)
        if info.is_dir():
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            with z.open(info) as src, target.open("wb") as dst:
                while chunk := src.read(_CHUNK):
                    written += len(chunk)
                    if written > limits.max_unpacked_bytes:
                        raise TooLarge(f"{name}: the zip unpacks to more than "
                                       f"{limits.max_unpacked_bytes} bytes")
                    dst.write(chunk)
        except (zipfile.BadZipFile, OSError, EOFError, NotImplementedError) as exc:
            raise BagError(f"{name}: zip member {info.filename!r} does not extract "
                           f"({exc})") from exc


def unpack(filename: str, data: bytes, into: Path,
           limits: UnpackLimits | None = None) -> Path:
    """The bag inside an upload: its folder (a zip of the folder, or of one bare file) or
    the bare ``.mcap``/``.db3`` written into ``into``."""
    limits = limits or UnpackLimits()
    name = Path(filename).name
    if zipfile.is_zipfile(io.BytesIO(data)):
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as z:
                _extract(name, z, into / "zip", limits)
        except zipfile.BadZipFile as exc:
            raise BagError(f"{name}: not a readable zip ({exc})") from exc
        root = into / "zip"
        metas = sorted(root.rglob("metadata.yaml"))
        if len(metas) > 1:
            raise BagError(f"{name}: the zip holds {len(metas)} bags (metadata.yaml files); "
                           "attach one at a time")
        if metas:
            return metas[0].parent
        files = sorted(p for p in root.rglob("*") if p.suffix in BAG_FILES and p.is_file())
        if len(files) == 1:
            return files[0]
        raise BagError(f"{name}: the zip holds no metadata.yaml and no single .mcap or .db3 "
                       "file (topic /odom not reached)")
    if name.endswith(BAG_FILES):
        target = into / f"upload{Path(name).suffix}"  # rosbags picks the reader by suffix
        target.write_bytes(data)
        return target
    raise BagError(f"{name}: expected a zipped bag folder, an .mcap or a .db3 file")
