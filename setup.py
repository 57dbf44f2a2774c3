"""bee_sim: an ament_python ROS 2 package that also installs with plain pip.

`pip install .` gives the world library (core, envs, reference policies, renderer); the
extras add the parts a user may not need: `[ros]` the service and its recordings, `[learners]`
the learned policies (torch), `[milp]` the MILP baselines, `[study]` the evaluation study,
`[dev]` the test and lint tools. requirements.txt pins them all for the workspace.
"""

from glob import glob

from setuptools import setup

PACKAGE = "bee_sim"
ROS = ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces", "mcap", "mcap-ros2-support"]
MILP = ["pulp", "highspy"]
LEARNERS = ["torch"]
ONNX = ["onnxruntime"]                    # a learned policy's ONNX export, acted without torch
ONNX_EXPORT = [*LEARNERS, "onnx", *ONNX]  # python -m bee_agents.onnx_export
STUDY = [*MILP, "scipy", "matplotlib"]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE, f"{PACKAGE}.core", f"{PACKAGE}.ros", f"{PACKAGE}.milp",
              f"{PACKAGE}.study", "bee_agents", "bee_retask"],
    package_data={f"{PACKAGE}.ros": ["fastdds_announce.xml"]},  # discovery.ANNOUNCE_PROFILE
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/checkpoints", sorted(glob("checkpoints/*.pt")
                                               + glob("checkpoints/*.onnx"))),
        ("bin", ["scripts/ros2", "scripts/bee-sim"]),
    ],
    python_requires=">=3.11",
    install_requires=["numpy>=2", "numba>=0.61", "PyYAML", "pillow", "gymnasium>=1",
                      "pettingzoo>=1.25"],
    extras_require={
        "ros": ROS,
        "learners": LEARNERS,
        "onnx": ONNX,
        "onnx-export": ONNX_EXPORT,
        "milp": MILP,
        "study": STUDY,
        "ray": ["ray"],                    # bee-sim evaluate --backend ray
        "all": [*ROS, *ONNX_EXPORT, *STUDY],
        "dev": ["pytest", "ruff", "mypy", "types-PyYAML", "rosbags"],  # rosbags: 2nd bag reader
    },
    zip_safe=True,
    maintainer="bee_sim developers",
    maintainer_email="dev@bee-sim.local",
    description="Bee-foraging multi-agent world (HDRL paper) as a library and a ROS 2 service.",
    license="Apache-2.0",
    entry_points={
        # policies above the world library, found by bee_sim.policies.make_policy
        "bee_sim.policies": [
            "ddqn = bee_agents.policy:make_ddqn",
            "pg = bee_agents.policy:make_pg",
            "ddqn-onnx = bee_agents.onnx_policy:make_ddqn_onnx",
            "pg-onnx = bee_agents.onnx_policy:make_pg_onnx",
            "hdrl = bee_agents.onnx_policy:make_hdrl",
        ],
        "console_scripts": [
            "bee-sim = bee_sim.cli:main",
            "world = bee_sim.ros.world_node:main",
            "agent = bee_sim.ros.agent_node:main",
            "agents = bee_sim.ros.agent_node:main_many",
            "retask = bee_sim.ros.retask_node:main",
            "inspect = bee_sim.ros.inspect_main:main",
            "replay = bee_sim.ros.replay_main:main",
            "recover = bee_sim.ros.recover_main:main",
            "milp = bee_sim.ros.milp_main:main",
        ],
    },
)
