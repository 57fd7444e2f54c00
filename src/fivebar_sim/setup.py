import glob
import os

from setuptools import setup

package_name = "fivebar_sim"
here = os.path.dirname(os.path.abspath(__file__))
config = sorted(glob.glob(os.path.join(here, "..", "..", "config", "*.yaml")))

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name, package_name + ".cli"],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob.glob("launch/*.launch.py")),
        ("share/" + package_name + "/config", [os.path.relpath(c, here) for c in config]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="fivebar developers",
    maintainer_email="dev@fivebar.invalid",
    description="Simulated harmonic-drive joints of the 5R, the fivebar command line and tools.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "fivebar = fivebar_sim.cli:main",
            "joint_sim_node = fivebar_sim.joint_sim_node:main",
            "recorder = fivebar_sim.recorder:main",
            "composed = fivebar_sim.composed:main",
        ],
    },
)
