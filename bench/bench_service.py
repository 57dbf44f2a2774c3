"""Service speed against a bare rclpy ping-pong of the same shape. Prints one JSON object.

    scripts/dev.sh bench bench_service [--horizon 500] [--seed 7] [--rounds 4]
                                       [--realtime-steps 2000] [--rate 50]

The runs take turns, in the ROS_DOMAIN_ID of the environment if one is set (they never
meet), else each kind in a domain of its own that this bench picks:

0. decide: one process per policy (greedy, then hdrl) that does what an agent does before its
   first answer (its imports, the policy loaded: `*_agent_ready_s` from process start), then
   times `policy.act` on one bee's observations of a default-config episode
   (`*_decide_ms_p50`, `_p99`). Alone on the machine, before the rest.
1. rounds (`--rounds`, default 4) of three runs, interleaved, because this machine's speed
   drifts by 2x within minutes: each odd round runs the one before it backwards (round_order),
   so over every two rounds each pair of runs a ratio compares goes in both orders, and a
   drift favours neither side. Every figure is the median over the rounds, and each ratio the
   median of the rounds' ratios (`per_round`):
   - service: `ros2 run bee_sim world --no-record --quiet --summary-json ...` (default config,
     10 agent processes, the markers as they are). Per-step latency is the world's own
     `step_seconds` (observations out to step applied); steps/s is steps / the world's
     episode wall time, which also covers what the world does after `step_seconds` stops the
     clock (the markers). The RSS of the agent processes is sampled from /proc.
   - service_learned: the same world with `--policy hdrl`, the shipped learned policy (ONNX
     Runtime in each agent process): what a learned agent costs the lockstep.
   - pingpong: one hub process and 10 peer processes, bare rclpy. Each step the hub publishes
     a real bee_interfaces/BeeObservation, filled to the default config's sizes, on each
     peer's topic and waits for all 10 peers to answer with a BeeAction. Same QoS
     (topics.LOCKSTEP), same executor style (EventsExecutor driven by spin_once), same steps.
2. service_no_markers, once: the world with `bee_sim.ros.markers.grid_markers` patched, in
   this bench's launcher only, to return an empty MarkerArray: what the markers cost.
3. realtime_greedy, then realtime_learned (`--realtime-steps`, default 2000; 0 skips them):
   the world at `--rate` (default 50 Hz) with greedy agents, then with hdrl agents; their
   late actions, and the steps they were late at. The goal is the learned run's; the greedy
   one beside it tells a host too busy for the rate from learned agents too slow for it.

`--learned-against FILE` adds a fourth run to each round, service_learned_against: hdrl
agents acting from FILE (another export of the policy, an older one for instance), and
`ratio_learned_steps_per_s_over_against`, the median of the rounds' ratios of the shipped
file's steps/s to FILE's: what a change to the export gives the lockstep, measured in turns.

For each run, the CPU time (utime + stime, from /proc) of every process over the timed steps
is reported per step and role (`*_cpu_ms_per_step_*`). When the machine has fewer cores than
processes, the step is bounded by that total over the number of cores, so the CPU ratio
explains most of the latency ratio. RSS is sampled every 0.2 s during the timed steps, and PSS
is read once at the end (shared libraries counted once).

The goals (issue 12), each a ratio to its peer measured in the same rounds: the service with
greedy agents at >= 0.85x the ping-pong's steps/s with a p99 <= 1.5x the ping-pong's; the
service with learned agents at >= 0.5x the service with greedy agents; learned agents ready
in < 3 s and deciding in <= 1 ms p99; and --rate 50 with learned agents over 2,000 steps with
0 late actions. `goal_met` is all of them. The service authenticates and checks every message
(issue 11) and its agents run a policy: the ping-pong does neither, so the ratios include
that cost.

Both run over the service's Fast DDS settings: UDP only, and the service's announcement
profile, unless FASTDDS_BUILTIN_TRANSPORTS or a Fast DDS profile says otherwise
(bee_sim.ros.discovery.fast_dds_defaults; docs/ros.md, "Transport").
With shared memory chosen, anything that deletes /dev/shm/fastrtps_* files by pattern while the
bench runs breaks its live runs; run it in a private /dev/shm then:
`unshare -m sh -c 'mount --make-rprivate /; mount -t tmpfs tmpfs /dev/shm; python bench/...'`.
"""

from __future__ import annotations

import argparse
import array
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor

from bee_interfaces.msg import BeeAction, BeeObservation
from bee_sim.config import load_config
from bee_sim.core import BeeFeature, FlowerFeature, n_actions
from bee_sim.ros.discovery import fast_dds_defaults
from bee_sim.ros.topics import LOCKSTEP

N_PEERS = 10
PP_PREFIX = "/bench_pingpong"

# the world with markers reduced to an empty MarkerArray; everything else is the shipped code
NO_MARKERS = ("import sys; from visualization_msgs.msg import MarkerArray; "
              "from bee_sim.ros import markers, world_node; "
              "markers.grid_markers = lambda *a, **k: MarkerArray(); "
              "sys.exit(world_node.main(sys.argv[1:]))")


# --------------------------------------------------------------------------- ping-pong roles

def observation_like_default():
    """A BeeObservation with the default config's array sizes (K tasks; the orphan list has
    its own topic, which changes only when a bee fails)."""
    cfg = load_config(None)
    K = cfg.env.max_tasks
    n_bee, n_flower = len(BeeFeature), len(FlowerFeature)
    rng = np.random.default_rng(0)
    f32 = lambda n: array.array("f", rng.random(n, dtype=np.float32).tobytes())
    i32 = lambda n: array.array("i", np.arange(n, dtype=np.int32).tobytes())
    u8 = lambda n: array.array("B", np.ones(n, dtype=np.uint8).tobytes())
    return BeeObservation(step=0, bee=0, bee_state=f32(n_bee), task_ids=i32(K),
                          tasks=f32(K * n_flower), task_mask=u8(K),
                          action_mask=u8(n_actions(K)), resend=False)


def run_peer(i: int) -> int:
    rclpy.init()
    node = rclpy.create_node(f"pp_peer_{i}")
    pub = node.create_publisher(BeeAction, f"{PP_PREFIX}/peer_{i}/action", LOCKSTEP)
    last = [time.monotonic()]

    def on_obs(msg):
        last[0] = time.monotonic()
        pub.publish(BeeAction(step=msg.step, bee=i, action=0, flower=-1, claimed=False))

    node.create_subscription(BeeObservation, f"{PP_PREFIX}/peer_{i}/observation", on_obs,
                             LOCKSTEP)
    ex = EventsExecutor()
    ex.add_node(node)
    try:
        while rclpy.ok() and time.monotonic() - last[0] < 20:
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


def run_hub(steps: int, out: str) -> int:
    rclpy.init()
    node = rclpy.create_node("pp_hub")
    pubs = [node.create_publisher(BeeObservation, f"{PP_PREFIX}/peer_{i}/observation", LOCKSTEP)
            for i in range(N_PEERS)]
    current = [-1]
    answered: set[int] = set()

    def on_action(msg):
        if msg.step == current[0]:
            answered.add(int(msg.bee))

    for i in range(N_PEERS):
        node.create_subscription(BeeAction, f"{PP_PREFIX}/peer_{i}/action", on_action, LOCKSTEP)
    ex = EventsExecutor()
    ex.add_node(node)
    msg = observation_like_default()

    def step(t: int, resend_every: float | None, deadline: float) -> bool:
        current[0] = t
        answered.clear()
        msg.step = t
        for i, pub in enumerate(pubs):
            msg.bee = i
            pub.publish(msg)
        last = time.monotonic()
        while len(answered) < N_PEERS:
            if time.monotonic() > deadline:
                return False
            ex.spin_once(timeout_sec=0.002)
            if resend_every and time.monotonic() - last > resend_every:  # start-up only
                for i, pub in enumerate(pubs):
                    if i not in answered:
                        msg.bee = i
                        pub.publish(msg)
                last = time.monotonic()
        return True

    # start-up: until every peer has answered (matched both ways), like the world's handshake
    start = time.monotonic()
    t = 0
    while not step(t, 0.2, start + 60):
        if time.monotonic() > start + 60:
            Path(out).write_text(json.dumps({"error": "peers never all answered"}))
            return 1
    for t in range(1, 11):  # warm-up, untimed
        step(t, 0.2, time.monotonic() + 5)
    seconds = []
    print("pingpong: timed steps start", flush=True)
    t0 = time.monotonic()
    for t in range(100, 100 + steps):
        s = time.perf_counter()
        if not step(t, None, time.monotonic() + 5):
            Path(out).write_text(json.dumps({"error": f"step {t}: a peer did not answer in 5 s"}))
            return 1
        seconds.append(time.perf_counter() - s)
    wall = time.monotonic() - t0
    print("pingpong: timed steps end", flush=True)
    Path(out).write_text(json.dumps({"step_seconds": seconds, "wall_s": wall,
                                     "startup_s": t0 - start}))
    node.destroy_node()
    rclpy.shutdown()
    return 0


def run_decide(policy: str, steps: int) -> int:
    """What an agent process does before its first answer (imports, the policy loaded), then
    `policy.act` on one bee's observations of a greedy episode, each timed. Prints JSON."""
    from bee_sim.core import World, generate
    from bee_sim.policies import make_policy
    from bee_sim.ros import agent_node  # noqa: F401 - what an agent imports
    cfg = load_config(None)
    t = time.perf_counter()
    pol = make_policy(policy, cfg, seed=7)
    load_s = time.perf_counter() - t
    print("ready", flush=True)
    world = World(cfg.replace(**{"env.horizon": steps}), [generate(cfg, 7)])
    greedy = make_policy("greedy", cfg)
    seconds = []
    while world.t < world.horizon:
        obs = world.obs
        for i in range(world.N):
            one = type(obs)(**{k: (v[:, i:i + 1] if k != "orphan_ids" else v)
                               for k, v in vars(obs).items()})
            t = time.perf_counter()
            pol.act(one)
            seconds.append(time.perf_counter() - t)
        world.step(*greedy.act(obs))
    ms = np.asarray(seconds[world.N:]) * 1000  # the first decisions warm the caches
    print(json.dumps({"load_s": load_s, "decide_ms_p50": float(np.percentile(ms, 50)),
                      "decide_ms_p99": float(np.percentile(ms, 99)), "decisions": len(ms)}),
          flush=True)
    return 0


# --------------------------------------------------------------------------- measuring

KINDS = ["pingpong", "service", "service_learned"]


def decide(policy: str, prefix: str) -> dict:
    """An agent's start-up (process start to its policy loaded) and its decisions, alone."""
    t = time.monotonic()
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--role", "decide",
                             "--policy", policy, "--steps", "200"], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None
    ready = None
    for line in proc.stdout:
        if line.strip() == "ready":
            ready = time.monotonic() - t
        elif line.startswith("{"):
            got = json.loads(line)
    if proc.wait() != 0 or ready is None:
        raise RuntimeError(f"the decide run of {policy} failed")
    return {f"{prefix}_agent_ready_s": round(ready, 3),
            f"{prefix}_policy_load_s": round(got["load_s"], 3),
            f"{prefix}_decide_ms_p50": round(got["decide_ms_p50"], 3),
            f"{prefix}_decide_ms_p99": round(got["decide_ms_p99"], 3),
            f"{prefix}_decisions": got["decisions"]}


def domains(n: int = 4) -> list[int]:
    """The ROS domain of each of the n runs: ROS_DOMAIN_ID for all of them if it is set, else
    n of this bench's own."""
    given = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if given:
        return [int(given)] * n
    base = 1 + (os.getpid() * n) % 90
    return [base + i for i in range(n)]


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], check=False,
                         capture_output=True, text=True)
    return [int(x) for x in out.stdout.split()]


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def proc_kb(pid: int, path: str, key: str) -> int | None:
    try:
        m = re.search(rf"^{key}:\s+(\d+) kB", Path(f"/proc/{pid}/{path}").read_text(), re.MULTILINE)
    except OSError:
        return None
    return int(m.group(1)) if m else None


def cpu_s(pid: int) -> float | None:
    """utime + stime of a live process, in seconds."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Window:
    """What a set of processes use between two moments (the timed steps): RSS every `period`
    s in a thread, PSS once at the end, and CPU time (utime + stime) from start to end."""

    def __init__(self, roles, period: float = 0.2):
        self.roles, self.period = roles, period  # roles(): {pid: role name}
        self.rss_kb: dict[str, list[int]] = {}
        self.pss_kb: dict[str, list[int]] = {}
        self.cpu0: dict[int, float] = {}
        self.cpu_by_role: dict[str, float] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._sample, daemon=True)

    def start(self) -> None:
        self.who = self.roles()
        self.cpu0 = {pid: cpu_s(pid) for pid in self.who}
        self.thread.start()

    def _sample(self) -> None:
        while not self.stop.wait(self.period):
            for pid, role in self.who.items():
                rss = proc_kb(pid, "status", "VmRSS")
                if rss:
                    self.rss_kb.setdefault(role, []).append(rss)

    def end(self) -> None:
        for pid, role in self.who.items():
            c0, c1 = self.cpu0.get(pid), cpu_s(pid)
            if c0 is not None and c1 is not None:
                self.cpu_by_role[role] = self.cpu_by_role.get(role, 0.0) + c1 - c0
            pss = proc_kb(pid, "smaps_rollup", "Pss")
            if pss:
                self.pss_kb.setdefault(role, []).append(pss)
        self.stop.set()
        self.thread.join()

    def memory(self, prefix: str, role: str) -> dict:
        rss = np.array(self.rss_kb.get(role) or [0]) / 1024
        pss = np.array(self.pss_kb.get(role) or [0]) / 1024
        return {f"{prefix}_rss_mb_mean": round(float(rss.mean()), 1),
                f"{prefix}_rss_mb_max": round(float(rss.max()), 1),
                f"{prefix}_pss_mb_mean": round(float(pss.mean()), 1),
                f"{prefix}_rss_samples": len(self.rss_kb.get(role, []))}

    def cpu(self, prefix: str, steps: int, wall: float) -> dict:
        out = {f"{prefix}_cpu_ms_per_step_{role}": round(1000 * v / steps, 3)
               for role, v in sorted(self.cpu_by_role.items())}
        total = sum(self.cpu_by_role.values())
        out[f"{prefix}_cpu_ms_per_step_total"] = round(1000 * total / steps, 3)
        out[f"{prefix}_cpu_cores_busy"] = round(total / wall, 2)
        return out


def watch(stream, needles: list[str], lines: list[str]) -> list[threading.Event]:
    """A thread that reads `stream` into `lines` and sets an event when each needle shows up
    (and all of them at EOF, so no one waits forever)."""
    events = [threading.Event() for _ in needles]

    def read() -> None:
        for line in stream:
            lines.append(line)
            for needle, ev in zip(needles, events, strict=True):
                if needle in line:
                    ev.set()
        for ev in events:
            ev.set()

    threading.Thread(target=read, daemon=True).start()
    return events


def latency(prefix: str, seconds, wall: float) -> dict:
    s = np.asarray(seconds) * 1000
    return {f"{prefix}_steps": len(s),
            f"{prefix}_steps_per_s": round(len(s) / wall, 1),
            f"{prefix}_step_ms_p50": round(float(np.percentile(s, 50)), 3),
            f"{prefix}_step_ms_p99": round(float(np.percentile(s, 99)), 3),
            f"{prefix}_step_ms_mean": round(float(s.mean()), 3)}


def service(prefix: str, argv: list[str], domain: int, tmp: Path) -> tuple[dict, str]:
    summary = tmp / f"{prefix}.json"
    cmd = [*argv, "--summary-json", str(summary)]
    proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out_lines: list[str] = []
    err_lines: list[str] = []
    # stderr: "... the episode starts"; stdout: "bee_sim world: ... N steps in X s" at the end
    started, = watch(proc.stderr, ["the episode starts"], err_lines)
    ended, = watch(proc.stdout, [" steps in "], out_lines)

    def roles() -> dict[int, str]:
        who = {proc.pid: "world"}
        for pid in children(proc.pid):
            c = cmdline(pid)
            who[pid] = "agents" if "/agent --bee " in c else ("retask" if "/retask" in c
                                                              else "other")
        return who

    started.wait(120)
    window = Window(roles)
    window.start()
    ended.wait(300)
    window.end()
    rc = proc.wait(timeout=60)
    if rc != 0 or not summary.exists():
        raise RuntimeError(f"{' '.join(cmd)} exited {rc}:\n{''.join(err_lines)[-2000:]}")
    result = json.loads(summary.read_text())
    steps, wall = len(result["step_seconds"]), result["wall_s"]
    out = latency(prefix, result["step_seconds"], wall)
    # the part of each step the world does after step_seconds stops the clock (markers, logs)
    out[f"{prefix}_untimed_ms_per_step"] = round(
        1000 * (wall - sum(result["step_seconds"])) / steps, 3)
    out[f"{prefix}_late_actions"] = result["late_actions"]
    out[f"{prefix}_late_steps"] = sorted({t for t, _ in result["late_at"]})  # when, for a cause
    out[f"{prefix}_failures"] = result["score"]["failures"]
    out[f"{prefix}_agent_processes"] = sum(r == "agents" for r in window.who.values())
    out.update(window.memory(f"{prefix}_agent", "agents"))
    out.update(window.cpu(prefix, steps, wall))
    return out, " ".join(cmd[:-2])


def pingpong(steps: int, domain: int, tmp: Path) -> tuple[dict, str, str]:
    me = [sys.executable, os.path.abspath(__file__)]
    env = ros_env(domain)
    peers = [subprocess.Popen([*me, "--role", "peer", "--peer", str(i)], env=env,
                              stdin=subprocess.DEVNULL) for i in range(N_PEERS)]
    out = tmp / "pingpong.json"
    hub_cmd = [*me, "--role", "hub", "--steps", str(steps), "--out", str(out)]
    try:
        hub = subprocess.Popen(hub_cmd, env=env, stdout=subprocess.PIPE, text=True)
        lines: list[str] = []
        started, ended = watch(hub.stdout, ["timed steps start", "timed steps end"], lines)
        window = Window(lambda: {hub.pid: "hub", **{p.pid: "peers" for p in peers}})
        started.wait(120)
        window.start()
        ended.wait(300)
        window.end()
        rc = hub.wait(timeout=60)
    finally:
        for p in peers:
            p.terminate()
        for p in peers:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    result = json.loads(out.read_text()) if out.exists() else {"error": "no result file"}
    if rc != 0 or "error" in result:
        raise RuntimeError(f"ping-pong hub exited {rc}: {result.get('error')}")
    res = latency("pingpong", result["step_seconds"], result["wall_s"])
    res.update(window.memory("pingpong_peer", "peers"))
    res.update(window.cpu("pingpong", len(result["step_seconds"]), result["wall_s"]))
    return (res, " ".join(hub_cmd[:-2]),
            " ".join([*me, "--role", "peer", "--peer", "<i>"]) + f"  (i = 0..{N_PEERS - 1})")


def round_order(kinds: list[str], r: int) -> list[str]:
    """Round r's order of the runs: turned by r // 2, and backwards in odd rounds. Each two
    rounds then run every pair both ways round; a plain turn each round (ABC, BCA, CAB) runs
    neighbours one way in all rounds but one, so a drift of the machine's speed within a
    round would favour one side of their ratio."""
    k = r // 2 % len(kinds)
    order = kinds[k:] + kinds[:k]
    return order[::-1] if r % 2 else order


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--horizon", type=int, default=500, help="steps per run (default 500)")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--rounds", type=int, default=4,
                        help="interleaved rounds of the three runs compared (default 4; odd "
                             "rounds run backwards, so an even count balances the orders); "
                             "each figure is the median over the rounds")
    parser.add_argument("--realtime-steps", type=int, default=2000,
                        help="steps of the real-time run with learned agents (0: none)")
    parser.add_argument("--rate", type=float, default=50.0, help="its rate (Hz, default 50)")
    parser.add_argument("--learned-against", metavar="FILE", default=None,
                        help="also run hdrl agents acting from FILE (an .onnx) in each round, "
                             "beside the shipped file")
    parser.add_argument("--policy", default="hdrl", help=argparse.SUPPRESS)
    parser.add_argument("--role", choices=["bench", "hub", "peer", "decide"], default="bench",
                        help=argparse.SUPPRESS)
    parser.add_argument("--peer", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=500, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "decide":
        sys.exit(run_decide(args.policy, args.steps))
    if args.role == "peer":
        sys.exit(run_peer(args.peer))
    if args.role == "hub":
        sys.exit(run_hub(args.steps, args.out))

    fast_dds_defaults()  # the service's own choices, for the ping-pong as well
    cfg = load_config(None)
    if cfg.env.bees != N_PEERS:
        sys.exit(f"bench_service: the default config has {cfg.env.bees} bees, expected {N_PEERS}")
    if shutil.which("ros2") is None:
        sys.exit("bench_service: ros2 is not on PATH: source install/setup.bash first")
    kinds = KINDS + (["service_learned_against"] if args.learned_against else [])
    domain = domains(len(kinds) + 3)
    world_args = ["--no-record", "--quiet", "--seed", str(args.seed), "--horizon",
                  str(args.horizon)]
    world = ["ros2", "run", "bee_sim", "world", *world_args]
    t_start = time.monotonic()
    result: dict = {"bench": "service", "config": cfg.source, "agents": N_PEERS,
                    "horizon": args.horizon, "seed": args.seed, "rounds": args.rounds,
                    "cpus": os.cpu_count(), "python": platform.python_version(),
                    "machine": platform.machine(), "kernel": platform.release(),
                    "rmw": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
                    "fastdds_builtin_transports": os.environ.get("FASTDDS_BUILTIN_TRANSPORTS",
                                                                 "(set by a profile)"),
                    "load_avg_1min_at_start": round(os.getloadavg()[0], 2)}
    for policy in ("greedy", "hdrl"):  # an agent's start-up and decisions, alone
        result.update(decide(policy, "learned" if policy == "hdrl" else "greedy"))
    runs: dict[str, list[dict]] = {k: [] for k in kinds}
    with tempfile.TemporaryDirectory(prefix="bench_service_") as tmp:
        tmp = Path(tmp)
        extras = {"service": [], "service_learned": ["--policy", "hdrl"],
                  "service_learned_against": ["--policy", "hdrl", "--checkpoint",
                                              str(args.learned_against)]}
        commands = {k: " ".join([*world, *extras[k]]) for k in kinds if k != "pingpong"}
        for r in range(args.rounds):  # interleaved, each round in another order
            for kind in round_order(kinds, r):
                if kind == "pingpong":
                    out, hub_cmd, peer_cmd = pingpong(args.horizon, domain[0], tmp)
                    commands["pingpong_hub"], commands["pingpong_peers"] = hub_cmd, peer_cmd
                else:
                    out, _ = service(kind, [*world, *extras[kind]], domain[kinds.index(kind)],
                                     tmp)
                runs[kind].append(out)
                print(f"bench_service: round {r + 1}/{args.rounds}: {kind} "
                      f"{out[f'{kind}_steps_per_s']} steps/s", file=sys.stderr, flush=True)
        nm, _ = service("service_no_markers", [sys.executable, "-c", NO_MARKERS, *world_args],
                        domain[len(kinds)], tmp)
        rt: dict = {}
        if args.realtime_steps:
            realtime = ["ros2", "run", "bee_sim", "world", "--no-record", "--quiet", "--seed",
                        str(args.seed), "--horizon", str(args.realtime_steps), "--rate",
                        str(args.rate), "--policy"]
            for k, (prefix, policy) in enumerate([("realtime_greedy", "greedy"),
                                                  ("realtime_learned", "hdrl")]):
                out, _ = service(prefix, [*realtime, policy], domain[len(kinds) + 1 + k], tmp)
                rt.update(out)
                commands[prefix] = " ".join([*realtime, policy])
    for rounds in runs.values():  # the median of each figure over the rounds; lists by round
        result.update({k: [x[k] for x in rounds] if isinstance(rounds[0][k], list)
                       else round(float(np.median([x[k] for x in rounds])), 3)
                       for k in rounds[0]})
    result.update(nm)
    paired = [{"service_over_pingpong_steps_per_s": s["service_steps_per_s"]
               / p["pingpong_steps_per_s"],
               "service_over_pingpong_p99": s["service_step_ms_p99"] / p["pingpong_step_ms_p99"],
               "learned_over_service_steps_per_s": ln["service_learned_steps_per_s"]
               / s["service_steps_per_s"]}
              for p, s, ln in zip(runs["pingpong"], runs["service"], runs["service_learned"],
                                  strict=True)]
    for i, against in enumerate(runs.get("service_learned_against", [])):
        paired[i]["learned_over_against_steps_per_s"] = (
            runs["service_learned"][i]["service_learned_steps_per_s"]
            / against["service_learned_against_steps_per_s"])
    result["per_round"] = [{k: round(v, 3) for k, v in r.items()} for r in paired]
    ratio = {k: round(float(np.median([r[k] for r in paired])), 3) for k in paired[0]}
    result["ratio_service_steps_per_s_over_pingpong"] = ratio["service_over_pingpong_steps_per_s"]
    result["ratio_service_p99_over_pingpong_p99"] = ratio["service_over_pingpong_p99"]
    result["ratio_learned_steps_per_s_over_service"] = ratio["learned_over_service_steps_per_s"]
    if args.learned_against:
        result["learned_against"] = str(args.learned_against)
        result["ratio_learned_steps_per_s_over_against"] = ratio[
            "learned_over_against_steps_per_s"]
    result["ratio_service_cpu_over_pingpong_cpu"] = round(
        result["service_cpu_ms_per_step_total"] / result["pingpong_cpu_ms_per_step_total"], 2)
    goals = {"service steps/s >= 0.85x the ping-pong's":
             result["ratio_service_steps_per_s_over_pingpong"] >= 0.85,
             "service p99 <= 1.5x the ping-pong's":
             result["ratio_service_p99_over_pingpong_p99"] <= 1.5,
             "learned agents' steps/s >= 0.5x greedy agents'":
             result["ratio_learned_steps_per_s_over_service"] >= 0.5,
             "learned agents start in < 3 s": result["learned_agent_ready_s"] < 3.0,
             "learned agents decide in <= 1 ms p99": result["learned_decide_ms_p99"] <= 1.0}
    if args.realtime_steps:
        result.update(rt)
        goals[f"--rate {args.rate:g} holds over {args.realtime_steps} steps with learned "
              f"agents (0 late)"] = (rt["realtime_learned_late_actions"] == 0
                                     and rt["realtime_learned_steps"] == args.realtime_steps)
    result["goals"] = goals
    result["goal_met"] = all(goals.values())
    # the markers are published after step_seconds stops the clock (at 10 Hz at most), so
    # their cost is the difference in the untimed part
    result["markers_ms_per_step"] = round(result["service_untimed_ms_per_step"]
                                          - result["service_no_markers_untimed_ms_per_step"], 3)
    result["commands"] = commands
    result["bench_runtime_s"] = round(time.monotonic() - t_start, 1)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
