"""ROS 2 shim: only the data_files colcon/ament need; all metadata lives in pyproject.toml."""

from glob import glob

from setuptools import setup

setup(
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/absorber_ros"]),
        ("share/absorber_ros", ["package.xml", "pyproject.toml"]),
        ("share/absorber_ros/launch", glob("launch/*.launch.py")),
        ("share/absorber_ros/scenarios", glob("scenarios/*.yaml")),
        ("share/absorber_ros/msgs_doc", glob("msgs_doc/*.md")),
        ("lib/absorber_ros", ["resource/bin/plant_node", "resource/bin/controller_node", "resource/bin/recorder"]),
    ],
)
