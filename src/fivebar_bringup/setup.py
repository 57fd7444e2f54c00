import glob

from setuptools import setup

package_name = "fivebar_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name, package_name + ".cli"],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob.glob("launch/*.launch.py")),
        ("share/" + package_name + "/config",
         sorted(glob.glob("config/*.yaml") + glob.glob("config/*.xml")
                + glob.glob("config/*.json"))),
        ("share/" + package_name + "/web", sorted(glob.glob("web/*"))),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="fivebar developers",
    maintainer_email="dev@fivebar.invalid",
    description=("Bring-up of the fivebar suite: config, launch, the fivebar command line, "
                 "recorder, player, analysis."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "fivebar = fivebar_bringup.entry:main",
            "recorder = fivebar_bringup.recorder:main",
            "composed = fivebar_bringup.composed:main",
        ],
    },
)
