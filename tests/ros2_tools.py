"""The upstream ROS 2 tools (`ros2`, launch, launch_ros, launch_testing) for the tests that use them as a user does.

They come from ``../shared/ros2-tools`` (`make setup` installs them when that folder exists). Without them the
tests that need them skip, naming the folder (`require_ros2_tools`); they never pass silently. A test that starts
`ros2 launch absorber_ros ...` runs the *installed* package: `require_current_install` fails when the installed
launch file is not the checkout's (run `make setup`).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ROS2_TOOLS = ROOT.parent / "shared" / "ros2-tools"
BIN = Path(sys.executable).parent
ROS2 = BIN / "ros2"
LAUNCH_FILE = "absorber.launch.py"
PIDS = re.compile(r"\[INFO\] \[([\w.-]+)-\d+\]: process started with pid \[(\d+)\]")


def require_ros2_tools() -> None:
    """Skip (with the folder's name and the install command) unless `ros2` and launch_ros are installed here."""
    try:
        import launch_ros  # noqa: F401
        import launch_testing  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"needs the upstream ROS 2 tools ({exc}): install {ROS2_TOOLS} with `sh {ROS2_TOOLS}/install.sh "
                    f"{sys.executable}` (make setup does when the folder exists)", allow_module_level=True)
    if not ROS2.exists():
        pytest.skip(f"needs the `ros2` command in {BIN}: install {ROS2_TOOLS} (make setup does when it exists)",
                    allow_module_level=True)


def require_current_install() -> Path:
    """The installed launch file, failing when it is not the checkout's (the installed copy is what runs)."""
    require_ros2_tools()
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = Path(get_package_share_directory("absorber_ros"))
    except PackageNotFoundError:
        pytest.fail("absorber_ros is not installed in this environment (ament index): run `make setup`")
    installed = share / "launch" / LAUNCH_FILE
    assert installed.read_text() == (ROOT / "launch" / LAUNCH_FILE).read_text(), \
        f"{installed} is not the checkout's launch file: run `make setup` (it reinstalls when sources change)"
    return installed


def ros_env(domain: int, **extra: str) -> dict[str, str]:
    """The environment of a `ros2` command: this venv first on PATH, localhost discovery, the test's domain, the
    checkout first on PYTHONPATH (the installed executables then run this checkout's code)."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               PATH=f"{BIN}{os.pathsep}{env.get('PATH', '')}",
               PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p))
    env.update(extra)
    return env


def ros2(domain: int, *args: str, timeout: float = 60.0, cwd: Path | None = None,
         check: bool = False) -> subprocess.CompletedProcess[str]:
    """Run one `ros2 ...` command to its end."""
    r = subprocess.run([str(ROS2), *args], env=ros_env(domain), capture_output=True, text=True, timeout=timeout,
                       cwd=cwd, stdin=subprocess.DEVNULL)
    if check:
        assert r.returncode == 0, f"ros2 {' '.join(args)} -> {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r


class Launch:
    """`ros2 launch absorber_ros absorber.launch.py ARGS` as a process, its output read as it comes."""

    def __init__(self, domain: int, cwd: Path, *args: str) -> None:
        self.log = cwd / f".launch-{time.monotonic_ns()}.log"
        self._fh = open(self.log, "w")  # noqa: SIM115 - closed in wait()
        self.proc = subprocess.Popen([str(ROS2), "launch", "absorber_ros", LAUNCH_FILE, *args], cwd=cwd,
                                     env=ros_env(domain), stdout=self._fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)

    @property
    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, pattern: str, timeout: float) -> bool:
        """Wait until the output matches the regular expression `pattern` (False: timeout or the launch ended)."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if re.search(pattern, self.output):
                return True
            if self.proc.poll() is not None:
                return bool(re.search(pattern, self.output))
            time.sleep(0.1)
        return False

    def pids(self) -> dict[str, int]:
        return {name: int(pid) for name, pid in PIDS.findall(self.output)}

    def wait(self, timeout: float) -> int:
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(30)
            raise AssertionError(f"ros2 launch did not end within {timeout} s\n{self.output[-4000:]}") from None
        finally:
            self._fh.close()
        return code

    def error_lines(self) -> list[str]:
        return [ln for ln in self.output.splitlines() if "[ERROR]" in ln]


def run_launch(domain: int, cwd: Path, *args: str, timeout: float = 240.0) -> tuple[int, str]:
    """One `ros2 launch` to its end: (exit code, output)."""
    la = Launch(domain, cwd, *args)
    code = la.wait(timeout)
    return code, la.output


def use_domain_here(domain: int) -> None:
    """For a launch run inside this process (launch_testing): its ROS node (launch_ros's lifecycle clients) and
    the processes it starts take the environment of this process, so the domain, localhost discovery and the
    checkout on PYTHONPATH are set here."""
    os.environ.update({k: v for k, v in ros_env(domain).items()
                       if k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "PYTHONPATH", "PYTHONUNBUFFERED",
                                "PATH")})


def scratch_dir(prefix: str) -> Path:
    """A temporary folder for a launch test's run, removed when the process that runs the launch test ends
    (launch_testing hands the folder to its test classes, which have no teardown of their own for it)."""
    import atexit
    import shutil
    import tempfile

    d = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, d, ignore_errors=True)
    return d
