"""Checks of an official archive's tar members before their bytes are used: plain relative paths only
(no absolute path, no ``..``), and a message naming what a member that is not a regular file is."""

from __future__ import annotations

import re
import tarfile
from pathlib import Path

from admbench.errors import AdmbenchError


def why(exc: BaseException) -> str:
    """The reason an archive could not be read, as one line (the exception's type where it is not a tar
    or I/O error)."""
    text = str(exc) or type(exc).__name__
    return text if isinstance(exc, (tarfile.TarError, OSError)) else f"{type(exc).__name__}: {text}"


def member_kind(member: tarfile.TarInfo) -> str:
    """What a member that is not a regular file is, for the message that refuses it."""
    if member.issym():
        return f"symbolic link to {member.linkname!r}"
    if member.islnk():
        return f"hard link to {member.linkname!r}"
    if member.isdev():
        return "device or FIFO"
    if member.issparse():
        return "sparse file"
    return f"tar member of type {member.type!r}"


def member_parts(archive: Path, member: tarfile.TarInfo) -> list[str]:
    """The member's path components, refusing absolute paths and ``..`` (a leading ``./`` is fine;
    the top directory ``.`` itself gives no components)."""
    name = member.name
    if name.startswith("/") or "\\" in name or re.match(r"[A-Za-z]:", name):
        raise AdmbenchError(f"member {name!r} has an absolute path", archive)
    parts = name.split("/")
    if ".." in parts:
        raise AdmbenchError(f"member {name!r} has a '..' component", archive)
    while parts and parts[0] == ".":
        parts.pop(0)
    if parts and parts[-1] == "":
        parts.pop()  # "train/" names a directory
    if not parts and member.isdir():
        return []  # "." or "./": the archive's own top directory
    if not parts or "" in parts or "." in parts:
        raise AdmbenchError(f"member {name!r} is not a plain relative path", archive)
    return parts
