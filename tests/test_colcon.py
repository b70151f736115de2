"""The guide's "With a full ROS 2 Jazzy install" section (docs/ros.md, which the README points to), run as written:
a colcon workspace built from the checkout,
``source install/setup.bash``, then every `ros2` command of the section, each asserted on what it prints.

Not run here: ``source /opt/ros/jazzy/setup.bash`` and ``rosdep install`` (no /opt/ros on this machine: the ROS
packages are the pip wheels, the `ros2` command and launch come from ../shared/ros2-tools, colcon from PyPI), and
``git clone`` (the checkout's files are copied into the workspace instead, uncommitted changes included).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
from ros2_tools import BIN, ROOT, require_ros2_tools

from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros
PAGE = ROOT / "docs" / "ros.md"
SECTION = ("## With a full ROS 2 Jazzy install", "Without ros2cli")
NOT_HERE = ("source /opt/ros/jazzy/setup.bash", "rosdep install", "git clone")


def readme_commands() -> list[str]:
    """Every `ros2 ...` line of the guide's colcon section (comment and a trailing `&` stripped)."""
    text = PAGE.read_text()
    section = text[text.index(SECTION[0]):text.index(SECTION[1])]
    out = []
    for block in re.findall(r"```bash\n(.*?)```", section, re.S):
        for line in block.splitlines():
            cmd = line.split("  #", 1)[0].strip().removesuffix("&").strip()
            if cmd.startswith("ros2 "):
                out.append(cmd)
    return out


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    require_ros2_tools()
    if not (BIN / "colcon").exists():
        pytest.skip(f"needs colcon in {BIN}: pip install colcon-common-extensions (the `test` extra has it)")
    ws = tmp_path_factory.mktemp("absorber_ws")
    src = ws / "src" / "absorber_ros"
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    for f in files:
        if (ROOT / f).is_file() and not f.startswith("runs/"):
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)
    r = subprocess.run([str(BIN / "colcon"), "build", "--packages-select", "absorber_ros"], cwd=ws, env=_env(0),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "1 package finished" in r.stdout, r.stdout + r.stderr
    _seed_kernel_cache(ws)
    return ws


def _seed_kernel_cache(ws: Path) -> None:
    """Numba's compiled kernels of the checkout, next to the installed sources (same source, same mtime: numba
    takes them), so that the test does not compile every kernel again (minutes on a loaded machine). A user's
    first run compiles them once; the launch file waits for that (the controller's configure)."""
    (site,) = (ws / "install" / "absorber_ros" / "lib").glob("python3*/site-packages")
    for f in (*ROOT.glob("absorber_ros/**/__pycache__/*.nbi"), *ROOT.glob("absorber_ros/**/__pycache__/*.nbc")):
        dest = site / f.relative_to(ROOT)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dest)


def _env(domain: int) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    env.update(PATH=f"{BIN}{os.pathsep}{env.get('PATH', '')}", ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


class Shell:
    """Commands in bash after ``source install/setup.bash`` of the workspace, in the test's domain."""

    def __init__(self, ws: Path, cwd: Path, domain: int) -> None:
        self.ws, self.cwd, self.env = ws, cwd, _env(domain)
        self.bg: list[tuple[subprocess.Popen[str], Path]] = []

    def _argv(self, cmd: str) -> list[str]:
        return ["bash", "-c", f"source {self.ws}/install/setup.bash && exec {cmd}"]

    def run(self, cmd: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run(self._argv(cmd), cwd=self.cwd, env=self.env, capture_output=True, text=True,
                              timeout=timeout, stdin=subprocess.DEVNULL)

    def until(self, cmd: str, text: str, timeout: float = 90.0) -> str:
        """Run `cmd` again until its output holds `text` (discovery takes its time)."""
        t_end, out = time.monotonic() + timeout, ""
        while time.monotonic() < t_end:
            r = self.run(cmd, timeout=60)
            out = r.stdout + r.stderr
            if text in out:
                return out
            time.sleep(1.0)
        raise AssertionError(f"`{cmd}` never printed {text!r}; last:\n{out}")

    def start(self, cmd: str) -> subprocess.Popen[str]:
        log = self.cwd / f"bg-{len(self.bg)}.log"
        p = subprocess.Popen(self._argv(cmd), cwd=self.cwd, env=self.env, stdout=open(log, "w"),  # noqa: SIM115
                             stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL, start_new_session=True)
        self.bg.append((p, log))
        return p

    def output(self, p: subprocess.Popen[str]) -> str:
        return next(log for q, log in self.bg if q is p).read_text(errors="replace")

    def stop(self, p: subprocess.Popen[str], timeout: float = 30.0) -> int:
        """SIGINT to the job's process group, as Ctrl-C or bash's ``kill -INT %1`` (`ros2 run` leaves the signal
        to its child, which gets it from the group); SIGKILL after `timeout`."""
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)
        return p.returncode

    def close(self) -> None:
        """Stop what was started in the background, and the `ros2` daemon the commands started in this domain."""
        for p, _ in self.bg:
            self.stop(p, 10)
        self.run("ros2 daemon stop", timeout=60)


def test_the_readme_ros_section_runs_in_a_colcon_workspace(workspace: Path, tmp_path: Path) -> None:
    cmds = readme_commands()
    run_dir = tmp_path / "run"
    sh = Shell(workspace, tmp_path, next_domain_id())
    tested: list[str] = []

    def readme(cmd: str) -> str:
        assert cmd in cmds, f"not in the guide's colcon section (docs/ros.md): {cmd}"
        tested.append(cmd)
        return cmd.replace("/tmp/run", str(run_dir))

    try:
        r = sh.run("ros2 pkg prefix absorber_ros")  # the workspace's package, not the venv's
        assert r.stdout.strip() == str(workspace / "install" / "absorber_ros"), r.stdout + r.stderr
        # the launch file: its arguments, then one run
        r = sh.run(readme("ros2 launch absorber_ros absorber.launch.py --show-args"))
        assert r.returncode == 0 and "'real_time_factor':" in r.stdout and "'prefix':" in r.stdout, r.stdout
        r = sh.run(readme("ros2 launch absorber_ros absorber.launch.py scenario:=default strategy:=two_stage"),
                   timeout=300)
        assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
        (folder,) = (tmp_path / "runs").iterdir()
        assert folder.name.endswith("_default_two_stage")
        s = json.loads((folder / "summary.json").read_text())
        assert s["complete"] and s["controller"] == "two_stage" and (folder / "run.mcap").stat().st_size > 0

        # by hand: recorder, controller, plant
        rec = sh.start(readme("ros2 run absorber_ros recorder --out /tmp/run/run.mcap"))
        ctrl = sh.start(readme("ros2 run absorber_ros controller_node --ros-args -p strategy:=assumed_kinematics "
                               "-p use_sim_time:=true"))
        plant = sh.start(readme("ros2 run absorber_ros plant_node --ros-args -p scenario:=default -p "
                                "out_dir:=/tmp/run -p wait_for_subscribers:=1 -p timing:=realtime -p "
                                "real_time_factor:=0.01"))  # a run of seconds: `ros2 topic hz` prints once a second
        assert sh.until(readme("ros2 lifecycle get /absorber/plant_node"), "active [3]")
        topics = sh.until(readme("ros2 topic list"), "/absorber/valve/command")
        want = {"/absorber/sensors/p1", "/absorber/truth", "/clock", "/diagnostics"}
        for name in sorted(want - set(topics.split())):  # a loaded machine discovers the writers one by one
            topics = sh.until("ros2 topic list", name)
        assert want <= set(topics.split()), topics
        watchers = {c: sh.start(readme(c)) for c in (
            "ros2 topic hz /absorber/sensors/p1", "ros2 topic echo /absorber/valve/command",
            "ros2 topic echo /absorber/sensors/T1", "ros2 topic echo /diagnostics")}
        for topic, n in (("/absorber/valve/command", 3), ("/absorber/sensors/p1", 3), ("/absorber/sensors/T1", 3),
                         ("/diagnostics", 2)):  # (plant or controller) + recorder + the watcher
            sh.until(f"ros2 topic info {topic}", f"Subscription count: {n}")
        out = sh.until(readme("ros2 service call /absorber/start_impact std_srvs/srv/Trigger"), "success=True")
        t_end = time.monotonic() + 120
        while not (run_dir / "summary.json").exists() and time.monotonic() < t_end:
            time.sleep(0.2)
        assert json.loads((run_dir / "summary.json").read_text())["complete"], sh.output(plant)
        assert sh.stop(rec) == 0 and (run_dir / "run.mcap").stat().st_size > 0, sh.output(rec)  # `kill -INT %1`
        for cmd, says in (("ros2 topic hz /absorber/sensors/p1", "average rate:"),  # hz prints once a second
                          ("ros2 topic echo /absorber/valve/command", "positions:"),
                          ("ros2 topic echo /absorber/sensors/T1", "temperature:"),
                          ("ros2 topic echo /diagnostics", "absorber_ros: plant_node")):
            t_end = time.monotonic() + 15
            while says not in sh.output(watchers[cmd]) and time.monotonic() < t_end:
                time.sleep(0.2)
            assert says in sh.output(watchers[cmd]), (cmd, sh.output(watchers[cmd]))

        out = sh.run(readme("ros2 param describe /absorber/plant_node impact.mass")).stdout
        assert "Type: double" in out and "Min value" in out, out
        out = sh.run(readme("ros2 param set /absorber/controller_node strategy passive")).stdout
        assert "Set parameter successful" in out, out
        r = sh.run("ros2 param set /absorber/controller_node strategy fastest")
        out = r.stdout + r.stderr
        assert "Setting parameter failed" in out and "not one of" in out, out
        out = sh.run(readme("ros2 service call /absorber/reset std_srvs/srv/Trigger")).stdout
        assert "success=True" in out and "rig reset" in out, out
        out = sh.run(readme("ros2 lifecycle set /absorber/plant_node deactivate")).stdout
        assert "Transitioning successful" in out, out
        out = sh.run("ros2 service call /absorber/start_impact std_srvs/srv/Trigger").stdout
        assert "success=False" in out and "inactive" in out, out
        for p in (plant, ctrl):
            assert sh.stop(p) == 0, sh.output(p)
    finally:
        sh.close()
    assert sorted(tested) == sorted(cmds), f"docs/ros.md commands this test does not run: {set(cmds) - set(tested)}"
    section = PAGE.read_text()
    assert all(c in section for c in NOT_HERE)  # the lines named above as not run here are still the guide's
