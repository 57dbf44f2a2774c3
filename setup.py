"""bee_sim: an ament_python ROS 2 package that also installs with plain pip."""

from glob import glob

from setuptools import setup

PACKAGE = "bee_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE, f"{PACKAGE}.core", f"{PACKAGE}.ros", f"{PACKAGE}.milp",
              f"{PACKAGE}.study", "bee_agents", "bee_retask"],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/checkpoints", sorted(glob("checkpoints/*.pt"))),
        ("bin", ["scripts/ros2", "scripts/bee-sim"]),
    ],
    python_requires=">=3.10",
    install_requires=["numpy", "PyYAML", "pillow", "gymnasium", "pettingzoo"],
    zip_safe=True,
    maintainer="bee_sim developers",
    maintainer_email="dev@bee-sim.local",
    description="Bee-foraging multi-agent world (HDRL paper) as a library and a ROS 2 service.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bee-sim = bee_sim.cli:main",
            "world = bee_sim.ros.world_node:main",
            "agent = bee_sim.ros.agent_node:main",
            "retask = bee_sim.ros.retask_node:main",
            "inspect = bee_sim.ros.inspect_main:main",
            "replay = bee_sim.ros.replay_main:main",
            "milp = bee_sim.ros.milp_main:main",
        ],
    },
)
