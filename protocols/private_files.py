"""Files that hold secrets: refuse shared ones, write new ones privately and atomically.

Key files, zenoh dictionaries and credential files are refused, as ssh refuses a private key,
when the group or other users may read or write them (:func:`check_private_file`); the message
names the fix (``chmod 600 FILE``). :func:`write_private_file` writes a file readable by its
owner only (mode 0600) through a temporary file in the same directory and ``os.replace``, so a
reader sees the old content or the new one, never half of it. :func:`runtime_dir` is where a
process keeps per-session secrets: ``$XDG_RUNTIME_DIR`` when it is a private directory of this
user, else a 0700 directory ``rover-hil-<uid>`` under the temporary directory.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from protocols.errors import ProtocolError


class PrivateFileError(ProtocolError, PermissionError):
    """A secret file (or its directory) that others may read or change."""


def check_private_file(path: str | os.PathLike[str], what: str = "key file") -> Path:
    """Return ``path`` if it is a regular file no group or other user may read or write.

    Raises :class:`PrivateFileError` (``... is readable by others; run chmod 600 FILE``), or
    ``FileNotFoundError``/``OSError`` from ``stat`` for a missing file.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise PrivateFileError(f"{what} {os.fspath(p)!r} does not exist") from None
    if not stat.S_ISREG(st.st_mode):
        raise PrivateFileError(f"{what} {os.fspath(p)!r} is not a regular file")
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise PrivateFileError(
            f"{what} {os.fspath(p)!r} is accessible by other users (mode "
            f"{stat.S_IMODE(st.st_mode):04o}); run chmod 600 {os.fspath(p)}")
    return p


def write_private_file(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` with mode 0600, atomically (temporary file + ``os.replace``)."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o600)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return p


def _private_dir(path: Path) -> bool:
    try:
        st = path.stat()
    except OSError:
        return False
    return (stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid()
            and not st.st_mode & (stat.S_IRWXG | stat.S_IRWXO))


def runtime_dir(environ: dict[str, str] | None = None) -> Path:
    """This user's private directory for session secrets (created if needed, mode 0700).

    ``$XDG_RUNTIME_DIR`` if set to a directory only this user can enter; otherwise
    ``<tempdir>/rover-hil-<uid>``, created 0700 and refused if another user owns it or it is
    open to others (someone could have planted it).
    """
    env = os.environ if environ is None else environ
    xdg = env.get("XDG_RUNTIME_DIR")
    if xdg and _private_dir(Path(xdg)):
        return Path(xdg)
    path = Path(tempfile.gettempdir()) / f"rover-hil-{os.getuid()}"
    try:
        path.mkdir(mode=0o700)
    except FileExistsError:
        pass
    if not _private_dir(path):
        raise PrivateFileError(
            f"{os.fspath(path)!r} is not a private directory of this user; remove it or set "
            "XDG_RUNTIME_DIR")
    return path
