"""sats_car_ros: control core, controller node, PWM output, motor characterisation."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "sats_car_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test*"]),
    package_data={PACKAGE: ["data/*.csv"]},
    data_files=[
        # `ros2 run sats_car_ros <executable>` on a native ROS 2 install looks in lib/<package>.
        (f"lib/{PACKAGE}", glob("scripts/*")),
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/data", glob(f"{PACKAGE}/data/*.csv")),
    ],
    install_requires=["setuptools"],
    # track.track_file hands out file paths into the package's data/.
    zip_safe=False,
    maintainer="sats maintainers",
    maintainer_email="sats-maintainers@users.noreply.github.com",
    description=__doc__,
    license="GPL-2.0-only",
    entry_points={
        "console_scripts": [
            "sats-controller = sats_car_ros.controller_node:main",
            "sats-characterize = sats_car_ros.characterize:main",
            "sats-master = sats_car_ros.master_node:main",
            "sats-migrate = sats_car_ros.migrate:main",
        ],
    },
)
