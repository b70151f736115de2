"""The ROS 2 package: package.xml for catkin_pkg, ament index + executables after a non-editable install."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import time
import tomllib
import types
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


def test_launch_file_is_valid_python_and_loads_with_launch_ros() -> None:
    src = (ROOT / "launch" / "absorber.launch.py").read_text()
    tree = ast.parse(src)
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    pytest.importorskip("launch_ros")  # not in the pip wheels; runs on full Jazzy installs
    mod = _load_launch_file()
    assert mod.generate_launch_description().entities


class _Action:
    """Stands in for every launch / launch_ros action: keeps its keyword arguments."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.args, self.kwargs = args, kwargs


def _fake_launch_modules() -> dict[str, types.ModuleType]:
    mods = {name: types.ModuleType(name) for name in (
        "launch", "launch.actions", "launch.event_handlers", "launch.events", "launch.substitutions",
        "launch_ros", "launch_ros.actions")}

    class LaunchDescription(_Action):
        @property
        def entities(self) -> list:
            return list(self.args[0])

    mods["launch"].LaunchDescription = LaunchDescription
    for mod, names in (("launch.actions", ("DeclareLaunchArgument", "EmitEvent", "LogInfo", "OpaqueFunction",
                                           "RegisterEventHandler", "ExecuteProcess", "GroupAction")),
                       ("launch.event_handlers", ("OnProcessExit",)), ("launch.events", ("Shutdown",)),
                       ("launch.substitutions", ("LaunchConfiguration",)), ("launch_ros.actions", ("Node",))):
        for n in names:
            setattr(mods[mod], n, type(n, (_Action,), {}))
    return mods


def _load_launch_file(fake: bool = False) -> types.ModuleType:
    import importlib.util

    spec = importlib.util.spec_from_file_location("absorber_launch", ROOT / "launch" / "absorber.launch.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    if not fake:
        spec.loader.exec_module(mod)
        return mod
    saved = {k: sys.modules.get(k) for k in _fake_launch_modules()}
    sys.modules.update(_fake_launch_modules())
    try:
        spec.loader.exec_module(mod)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return mod


def _launch(monkeypatch: pytest.MonkeyPatch, cwd: Path, **args: str) -> tuple[types.ModuleType, dict[str, _Action],
                                                                                list[_Action]]:
    """The launch file's actions for `args` (fake launch modules; the OpaqueFunction run in `cwd`)."""
    monkeypatch.chdir(cwd)
    mod = _load_launch_file(fake=True)
    ld = mod.generate_launch_description()
    declared = {e.kwargs.get("name", e.args[0] if e.args else None): e for e in ld.entities
                if type(e).__name__ == "DeclareLaunchArgument"}
    opaque = [e for e in ld.entities if type(e).__name__ == "OpaqueFunction"]
    assert len(opaque) == 1
    configs = {n: d.kwargs["default_value"] for n, d in declared.items()}
    configs.update(args)
    actions = opaque[0].kwargs["function"](types.SimpleNamespace(launch_configurations=configs))
    nodes = {a.kwargs["executable"]: a for a in actions if type(a).__name__ == "Node"}
    return mod, nodes, actions


def _argv_value(argv: list[str], flag: str) -> str:
    return argv[argv.index(flag) + 1]


def test_launch_file_records_by_default_into_a_new_run_folder(monkeypatch, tmp_path) -> None:
    mod, nodes, actions = _launch(monkeypatch, tmp_path)
    assert {"plant_node", "controller_node", "recorder"} == set(nodes)
    rec = nodes["recorder"].kwargs
    assert rec["package"] == "absorber_ros" and rec["namespace"] == "/absorber"
    out = Path(_argv_value(rec["arguments"], "--out"))
    assert out.name == "run.mcap" and out.parent.parent == tmp_path / "runs"
    stamp, rest = out.parent.name[:19], out.parent.name[19:]
    time.strptime(stamp, mod.TIME_FORMAT)  # rosbag2's default bag-name format
    assert rest == "_default_assumed_kinematics"
    assert _argv_value(rec["arguments"], "--namespace") == "absorber" and "--overwrite" not in rec["arguments"]
    meta = json.loads(Path(_argv_value(rec["arguments"], "--metadata-json")).read_text())
    assert meta["controller"] == "assumed_kinematics" and "error" not in meta
    assert _argv_value(rec["arguments"], "--result-json") == str(out.parent / "summary.json")
    plant = nodes["plant_node"].kwargs["parameters"][0]
    assert plant["wait_for_subscribers"] == 1 and plant["out_dir"] == str(out.parent)  # the plant waits for it
    for n in nodes.values():
        assert not n.kwargs.get("remappings")
    exits = [a.args[0] for a in actions if type(a).__name__ == "RegisterEventHandler"]
    assert {e.kwargs["target_action"] for e in exits} == {nodes["plant_node"], nodes["recorder"]}


def test_launch_file_namespace_moves_clock_and_diagnostics_and_record_false(monkeypatch, tmp_path) -> None:
    _, nodes, _ = _launch(monkeypatch, tmp_path, namespace="rig2", out_dir=str(tmp_path / "r2"), overwrite="true",
                          scenario="scenarios/default.yaml", wait_for_subscribers="2")
    for name in ("plant_node", "controller_node", "recorder"):
        assert nodes[name].kwargs["namespace"] == "/rig2"
    for name in ("plant_node", "controller_node"):
        assert set(nodes[name].kwargs["remappings"]) == {("/clock", "/rig2/clock"),
                                                         ("/diagnostics", "/rig2/diagnostics")}
    argv = nodes["recorder"].kwargs["arguments"]
    assert _argv_value(argv, "--namespace") == "rig2" and "--overwrite" in argv
    assert _argv_value(argv, "--out") == str(tmp_path / "r2" / "run.mcap")
    assert nodes["plant_node"].kwargs["parameters"][0]["wait_for_subscribers"] == 3
    _, nodes, _ = _launch(monkeypatch, tmp_path / "r2", record="false")
    assert set(nodes) == {"plant_node", "controller_node"}
    assert nodes["plant_node"].kwargs["parameters"][0]["wait_for_subscribers"] == 0
    assert not (tmp_path / "r2" / "runs").exists()


def test_launch_file_refuses_an_out_dir_holding_a_recording(monkeypatch, tmp_path) -> None:
    old = tmp_path / "old"
    old.mkdir()
    (old / "run.mcap").write_bytes(b"earlier run")
    _, nodes, actions = _launch(monkeypatch, tmp_path, out_dir=str(old))
    assert nodes == {}  # nothing started
    assert [type(a).__name__ for a in actions] == ["LogInfo", "EmitEvent"]
    assert "overwrite:=true" in actions[0].kwargs["msg"]
    assert sorted(p.name for p in old.iterdir()) == ["run.mcap"] and (old / "run.mcap").read_bytes() == b"earlier run"


def _installed_here() -> str | None:
    """Version of absorber_ros installed in this interpreter's environment (None if none)."""
    r = subprocess.run([sys.executable, "-c", "import importlib.metadata as m, sys\n"
                        "try: print(m.version('absorber_ros'))\nexcept m.PackageNotFoundError: print('-')"],
                       capture_output=True, text=True, timeout=60, cwd="/")
    return None if r.stdout.strip() == "-" else r.stdout.strip()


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
