"""sats_sim: vehicle dynamics, the oval track, software in the loop, fast mode, research sims."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "sats_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test*"]),
    package_data={PACKAGE: ["data/*.yaml", "attacks/*.yaml"]},
    data_files=[
        # `ros2 run sats_sim <executable>` on a native ROS 2 install looks in lib/<package>.
        (f"lib/{PACKAGE}", glob("scripts/*")),
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/data", glob("sats_sim/data/*.yaml")),
        (f"share/{PACKAGE}/attacks", glob("sats_sim/attacks/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="sats maintainers",
    maintainer_email="sats-maintainers@users.noreply.github.com",
    description=__doc__,
    license="GPL-2.0-only",
    entry_points={
        "console_scripts": [
            "sats-sim = sats_sim.cli:main",
            "sats-attack = sats_sim.attack_live:main",
        ]
    },
)
