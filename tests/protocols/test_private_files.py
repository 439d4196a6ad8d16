"""Secret files: shared ones refused with the fix named, new ones private and atomic, and the
per-session credential of an emulator port."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from protocols.private_files import (
    PrivateFileError,
    check_private_file,
    runtime_dir,
    write_private_file,
)
from protocols.zenoh_config import (
    UserPassword,
    create_session_credentials,
    find_session_credentials,
    remove_session_credentials,
    remove_stale_session_credentials,
    session_credentials_path,
)


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660, 0o602])
def test_files_others_may_use_are_refused_with_the_fix(tmp_path: Path, mode: int) -> None:
    f = tmp_path / "k.key"
    f.write_bytes(b"x")
    f.chmod(mode)
    with pytest.raises(PrivateFileError, match=f"run chmod 600 {f}$"):
        check_private_file(f)
    f.chmod(0o600)
    assert check_private_file(f) == f


def test_missing_file_and_directory_are_refused(tmp_path: Path) -> None:
    with pytest.raises(PrivateFileError, match="does not exist"):
        check_private_file(tmp_path / "nope")
    with pytest.raises(PrivateFileError, match="not a regular file"):
        check_private_file(tmp_path)


def test_write_private_file_is_0600_and_replaces_atomically(tmp_path: Path) -> None:
    f = tmp_path / "state"
    f.write_bytes(b"old")
    f.chmod(0o644)
    write_private_file(f, b"new")
    assert f.read_bytes() == b"new"
    assert stat.S_IMODE(os.stat(f).st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state"]


def test_runtime_dir_prefers_a_private_xdg_dir(tmp_path: Path, monkeypatch) -> None:
    xdg = tmp_path / "xdg"
    xdg.mkdir(mode=0o700)
    assert runtime_dir({"XDG_RUNTIME_DIR": str(xdg)}) == xdg
    xdg.chmod(0o755)  # open to others: not used
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    fallback = runtime_dir({"XDG_RUNTIME_DIR": str(xdg)})
    assert fallback == tmp_path / f"rover-hil-{os.getuid()}"
    assert stat.S_IMODE(os.stat(fallback).st_mode) == 0o700
    fallback.chmod(0o777)  # someone opened (or planted) it
    with pytest.raises(PrivateFileError, match="not a private directory"):
        runtime_dir({})


def test_session_credential_life_cycle(tmp_path: Path) -> None:
    env = {"XDG_RUNTIME_DIR": str(tmp_path)}
    tmp_path.chmod(0o700)
    assert find_session_credentials(7450, env) is None
    path, auth = create_session_credentials(7450, env)
    assert path == session_credentials_path(7450, env) == tmp_path / "rover-hil-emulator-7450.users"
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert path.read_text() == f"{auth.user}:{auth.password}\n"
    assert auth.user == f"emulator-{os.getpid()}" and len(auth.password) >= 32
    assert find_session_credentials(7450, env) == auth
    assert find_session_credentials(7451, env) is None  # another port, another emulator
    path.chmod(0o644)
    assert find_session_credentials(7450, env) is None  # a shared file is not trusted
    path.chmod(0o600)
    remove_session_credentials(path, UserPassword("someone", "else"))
    assert path.exists()  # not ours (a successor's): left alone
    remove_session_credentials(path, auth)
    assert not path.exists()
    remove_session_credentials(path, auth)  # twice is harmless


def test_a_killed_emulators_credential_is_ignored_and_swept(tmp_path: Path) -> None:
    import subprocess
    import sys

    env = {"XDG_RUNTIME_DIR": str(tmp_path)}
    tmp_path.chmod(0o700)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)  # that process has exited
    path = session_credentials_path(7452, env)
    write_private_file(path, f"emulator-{pid}:secret\n".encode())
    assert find_session_credentials(7452, env) is None
    assert remove_stale_session_credentials(7452, env) and not path.exists()
    _, auth = create_session_credentials(7452, env)  # this process: alive
    assert find_session_credentials(7452, env) == auth
    assert not remove_stale_session_credentials(7452, env)
    assert find_session_credentials(7452, env) == auth
