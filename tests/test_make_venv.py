"""tools/make_venv.sh (run by `make setup`): an interpreter that cannot make a venv is named,
with the package to install, before anything is created."""
import os
import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_a_base_python_without_ensurepip_is_named_with_the_package_to_install(tmp_path):
    fake = tmp_path / "python3"  # answers every check with a failure, as one without venv does
    fake.write_text("#!/bin/sh\nexit 1\n")
    fake.chmod(0o755)
    r = subprocess.run(["bash", str(ROOT / "tools" / "make_venv.sh"), str(tmp_path / "v")],
                       env={**os.environ, "BASE_PYTHON": str(fake)}, capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert f"{fake} cannot make a venv (no ensurepip)" in r.stderr
    assert "python3-venv" in r.stderr
    assert not (tmp_path / "v").exists()
