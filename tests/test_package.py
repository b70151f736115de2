"""The ROS 2 package: package.xml for catkin_pkg, ament index + executables after a non-editable install."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import absorber_ros

ROOT = Path(__file__).resolve().parent.parent


def test_package_xml_is_valid_ament_python() -> None:
    catkin = pytest.importorskip("catkin_pkg.package")
    pkg = catkin.parse_package(str(ROOT / "package.xml"))
    pkg.validate()
    assert pkg.name == "absorber_ros" and pkg.get_build_type() == "ament_python"
    deps = {d.name for d in pkg.exec_depends}
    assert {"rclpy", "sensor_msgs", "geometry_msgs", "trajectory_msgs", "std_srvs", "diagnostic_msgs",
            "rosgraph_msgs"} <= deps
    assert pkg.version == absorber_ros.__version__  # the version's one home (tests/test_metadata.py)


def test_console_scripts_and_bin_wrappers_point_at_the_node_mains() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["plant_node"] == "plant_node.main:main"
    assert scripts["controller_node"] == "controller_node.main:main"
    assert scripts["recorder"] == "absorber_ros.ros.recorder:main"
    for name, module in (("plant_node", "plant_node.main"), ("controller_node", "controller_node.main"),
                         ("recorder", "absorber_ros.ros.recorder")):
        path = ROOT / "resource" / "bin" / name
        text = path.read_text()
        assert text.startswith("#!") and f"from {module} import main" in text
        assert os.access(path, os.X_OK), f"{path} is not executable"


def test_launch_file_loads_with_the_real_launch_ros() -> None:
    """The launch file's description through upstream launch_ros: every `LAUNCH_ARGS` entry declared with its
    default (what it does is tested through the real `ros2 launch`: tests/test_launch.py)."""
    from ros2_tools import require_ros2_tools

    require_ros2_tools()
    import importlib.util

    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from absorber_ros.launcher import LAUNCH_ARGS

    spec = importlib.util.spec_from_file_location("absorber_launch", ROOT / "launch" / "absorber.launch.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    entities = mod.generate_launch_description().entities
    declared = {e.name: e.default_value for e in entities if isinstance(e, DeclareLaunchArgument)}
    assert list(declared) == [a.name for a in LAUNCH_ARGS]
    for a in LAUNCH_ARGS:
        assert "".join(s.text for s in declared[a.name]) == a.default, a.name
    assert sum(isinstance(e, OpaqueFunction) for e in entities) == 1


def _installed_here() -> str | None:
    """Version of absorber_ros installed in this interpreter's environment (None if none)."""
    r = subprocess.run([sys.executable, "-c", "import importlib.metadata as m, sys\n"
                        "try: print(m.version('absorber_ros'))\nexcept m.PackageNotFoundError: print('-')"],
                       capture_output=True, text=True, timeout=60, cwd="/")
    return None if r.stdout.strip() == "-" else r.stdout.strip()


@pytest.mark.slow  # the full pip install into a fresh prefix (issue 29: under -m slow)
def test_non_editable_install_is_found_by_ament_index(tmp_path: Path) -> None:
    pytest.importorskip("wheel", reason="the offline install test builds with --no-build-isolation")
    prefix = tmp_path / "prefix"
    installed_before = _installed_here()
    # --ignore-installed: without it pip uninstalls the package from this environment first
    # (then `make test` leaves .venv without its `absorber` script)
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                        "--no-compile", "--ignore-installed", "--prefix", str(prefix), str(ROOT)],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert _installed_here() == installed_before, "the install test changed this environment's installation"
    share = prefix / "share"
    for script in ("absorber", "plant_node", "controller_node", "recorder"):  # console scripts for pip users, on PATH
        assert (prefix / "bin" / script).is_file(), f"no bin/{script}: setup.cfg must not redirect install_scripts"
    assert (share / "ament_index" / "resource_index" / "packages" / "absorber_ros").is_file()
    assert (share / "absorber_ros" / "package.xml").is_file()
    assert (share / "absorber_ros" / "launch" / "absorber.launch.py").is_file()
    assert (share / "absorber_ros" / "msgs_doc" / "topics.md").is_file()
    probe = ("import os, sys\n"
             "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
             "p = get_package_prefix('absorber_ros'); print(p); print(get_package_share_directory('absorber_ros'))\n"
             "for exe in ('plant_node', 'controller_node', 'recorder'):\n"
             "    f = os.path.join(p, 'lib', 'absorber_ros', exe)\n"
             "    assert os.path.isfile(f) and os.access(f, os.X_OK), f\n")
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix))
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    found, share_dir = r.stdout.split()
    assert Path(found) == prefix and Path(share_dir) == share / "absorber_ros"
    # the installed executable really starts the node (a bad scenario: exits 2 naming it, no DDS needed)
    site = next(prefix.glob("lib/python*/site-packages"))
    env["PYTHONPATH"] = str(site)
    r = subprocess.run([sys.executable, str(prefix / "lib" / "absorber_ros" / "plant_node"), "--ros-args", "-p",
                        "scenario:=nope"], capture_output=True, text=True, env=env, timeout=60, cwd=tmp_path)
    assert r.returncode == 2 and "`scenario`" in r.stderr, r.stderr
    # `ros2 run absorber_ros recorder` runs the recorder: an existing --out is refused (exit 2) before DDS starts
    taken = tmp_path / "taken.mcap"
    taken.write_bytes(b"x")
    r = subprocess.run([sys.executable, str(prefix / "lib" / "absorber_ros" / "recorder"), "--out", str(taken),
                        "--ros-args", "-p", "use_sim_time:=true"], capture_output=True, text=True, env=env,
                       timeout=60, cwd=tmp_path)
    assert r.returncode == 2 and "--overwrite" in r.stderr and taken.read_bytes() == b"x", r.stderr
