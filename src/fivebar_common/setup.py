from setuptools import setup

package_name = "fivebar_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="fivebar developers",
    maintainer_email="dev@fivebar.invalid",
    description="Wire format and shared rclpy plumbing of the fivebar nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
        ],
    },
)
