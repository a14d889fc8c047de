"""Where the config/ folder is found: an edit to the checkout's config/ takes effect for the
checkout's own .venv (``make setup`` installs a copy into it, which used to win silently)."""
import os
import pathlib
import subprocess
import venv

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _in_venv(prefix: pathlib.Path, code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "TWIP_CONFIG_DIR"}
    env["PYTHONPATH"] = str(ROOT / "twip_msgs_py")
    return subprocess.run([str(prefix / "bin" / "python"), "-c", code], env=env, check=True,
                          capture_output=True, text=True).stdout.strip()


def test_the_checkout_whose_venv_runs_us_provides_config(tmp_path):
    code = "from twip_msgs_py.paths import _checkout_of_venv as f; print(f())"
    checkout = tmp_path / "checkout"
    (checkout / "twip_bringup").mkdir(parents=True)
    (checkout / "twip_bringup" / "setup.py").write_text("")
    (checkout / "config").mkdir()
    (checkout / "config" / "design.yaml").write_text("x: 1\n")
    venv.create(checkout / ".venv", with_pip=False)
    assert _in_venv(checkout / ".venv", code) == f"[PosixPath('{checkout / 'config'}')]"
    other = tmp_path / "elsewhere"  # a venv not inside a twip checkout: nothing
    venv.create(other / ".venv", with_pip=False)
    assert _in_venv(other / ".venv", code) == "[]"
