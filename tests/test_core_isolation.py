"""The core (absorber_ros minus absorber_ros/ros/) imports and runs with rclpy and the messages absent."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT

BLOCK = """
import importlib, pkgutil, sys

class Block:
    def find_spec(self, name, path=None, target=None):
        root = name.split('.')[0]
        if root == 'rclpy' or root.endswith('_msgs') or root in ('std_srvs', 'builtin_interfaces'):
            raise ImportError(f'blocked: {name}')
        return None

sys.meta_path.insert(0, Block())
import absorber_ros
names = [m.name for m in pkgutil.walk_packages(absorber_ros.__path__, 'absorber_ros.')
         if not m.name.startswith('absorber_ros.ros') and not m.name.endswith('__main__')]
for n in names:
    importlib.import_module(n)
from absorber_ros.sim import simulate
from absorber_ros.scenario_file import load_scenario
m = simulate(load_scenario('default'), 'passive').metrics
print(len(names), round(m['optimality_ratio'], 3))
"""


def test_core_imports_without_rclpy():
    r = subprocess.run([sys.executable, "-c", BLOCK], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    n, ratio = r.stdout.split()
    assert int(n) >= 10 and float(ratio) > 1.5
