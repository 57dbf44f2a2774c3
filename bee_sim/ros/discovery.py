"""How the run's processes find each other: over UDP unless told otherwise, with participants
that announce themselves often while a run starts, a world that hosts its run's Fast DDS
discovery server (`world --discovery-server`), and a warning for a domain
whose ports are not safe.

Why: with ROS 2's default discovery every participant announces itself, and every one of its
endpoints, to every other participant: the metatraffic grows with the square of the processes.
A world of 40 bees, one process each, on a 2-core machine overflows the sockets with it, and
some pairs never match (docs/ros.md, "Discovery"). With a discovery server each process talks
discovery only with the server, which passes on only the endpoints that match; the data still
goes straight from process to process.

The world's own participant is the server (a Fast DDS XML profile written for this process
alone), and the processes it starts are its clients (`ROS_DISCOVERY_SERVER`). No other program
is needed. A process started by hand joins with `ROS_DISCOVERY_SERVER=<host>:<port>`.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

# The GUID prefix a client expects of the first server in ROS_DISCOVERY_SERVER ("44.53.<i>..."
# for the i-th entry): Fast DDS's own convention, so the plain variable finds this server.
SERVER_PREFIX = "44.53.00.5f.45.50.52.4f.53.49.4d.41"
DEFAULT_PORT = 11811  # Fast DDS's default discovery server port
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
TRANSPORT_VARIABLE = "FASTDDS_BUILTIN_TRANSPORTS"
FAST_DDS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
ANNOUNCE_PROFILE = Path(__file__).with_name("fastdds_announce.xml")
SAFE_DOMAINS = 101  # 7400 + 250 x domain and up stays below Linux's ephemeral ports (32768)

_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="bee_sim_discovery_server" is_default_profile="true">
    <rtps>
      <prefix>{prefix}</prefix>
      <builtin>
        <discovery_config>
          <discoveryProtocol>SERVER</discoveryProtocol>
        </discovery_config>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>{host}</address><port>{port}</port></udpv4></locator>
        </metatrafficUnicastLocatorList>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


def fast_dds_defaults(env: dict[str, str] | None = None, *, announce: bool = True
                      ) -> dict[str, str]:
    """The service's Fast DDS settings for this process, and so for the processes it starts,
    wherever the user chose nothing. Call it before rclpy.init. Returns what it set.

    - UDP only (`FASTDDS_BUILTIN_TRANSPORTS=UDPv4`) unless a transport or a Fast DDS profile
      was chosen. Why: under start-up load, Fast DDS 2.14's shared-memory transport can unlink
      the port a starting process listens on; that process then hears nothing, for good, while
      everyone hears it (an agent with no hello after 60 s). Loops of a 10-agent world at 2 to
      4 times the test suite's load failed 6 of 185 runs over shared memory and 0 of 307 over
      UDP alone, which costs the lockstep nothing measurable (docs/ros.md, "Transport").
    - With `announce`, and unless a profile or a discovery server was chosen, the profile
      ANNOUNCE_PROFILE (`FASTRTPS_DEFAULT_PROFILES_FILE`, the name Fast DDS 2.14 reads): each
      participant announces itself more often while the run starts, so that one started
      after another's first announcements is found in a second, not three. A world that hosts
      the discovery server passes `announce=False`: its own profile comes next.
    """
    env = os.environ if env is None else env
    chosen: dict[str, str] = {}
    profile = any(env.get(name) for name in PROFILE_VARIABLES)
    if not profile and not env.get(TRANSPORT_VARIABLE):
        chosen[TRANSPORT_VARIABLE] = "UDPv4"
    if announce and not profile and not env.get("ROS_DISCOVERY_SERVER") \
            and ANNOUNCE_PROFILE.is_file():
        chosen[PROFILE_VARIABLES[0]] = str(ANNOUNCE_PROFILE)
    env.update(chosen)
    return chosen


@dataclass(frozen=True)
class DiscoveryServer:
    """Where the server listens: an IPv4 address of this machine and a UDP port."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT

    @classmethod
    def parse(cls, text: str) -> DiscoveryServer:
        """"PORT" or "HOST:PORT" (an IPv4 address); ValueError saying what is wrong."""
        host, _, port = text.rpartition(":")
        host = host or cls.host
        parts = host.split(".")
        if len(parts) != 4 or not all(p.isdigit() and int(p) < 256 for p in parts):
            raise ValueError(f"--discovery-server: expected PORT or IPV4:PORT, got {text!r}")
        if not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"--discovery-server: {port!r} is not a UDP port (1-65535)")
        return cls(host, int(port))

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def profile(self) -> str:
        """The Fast DDS profile that makes this process's participant the server."""
        return _PROFILE.format(prefix=SERVER_PREFIX, host=self.host, port=self.port)

    def host_here(self) -> Path:
        """Make this process the server: its profile file, named in this process's environment
        (before rclpy.init creates the participant). Returns the file, for `remove`.

        Refuses, with a one-line ValueError, what would silently make it something else: another
        RMW, a profiles file of the user's own, or a server this process is already a client of.
        """
        rmw = os.environ.get("RMW_IMPLEMENTATION", "")
        if rmw and rmw not in FAST_DDS:
            raise ValueError(f"--discovery-server needs Fast DDS; RMW_IMPLEMENTATION is {rmw}")
        for name in (*PROFILE_VARIABLES, "ROS_DISCOVERY_SERVER"):
            if os.environ.get(name):
                raise ValueError(f"--discovery-server writes its own Fast DDS profile; unset "
                                 f"{name} (it is {os.environ[name]!r})")
        fd, name = tempfile.mkstemp(prefix="bee_sim_discovery_", suffix=".xml")
        with os.fdopen(fd, "w") as f:
            f.write(self.profile())
        os.environ[PROFILE_VARIABLES[0]] = name
        return Path(name)

    def client_env(self, env: dict[str, str] | None = None) -> dict[str, str]:
        """The environment of a process this world starts: a client of the server."""
        out = dict(os.environ if env is None else env)
        for name in PROFILE_VARIABLES:
            out.pop(name, None)
        out["ROS_DISCOVERY_SERVER"] = self.address
        return out


def remove(profile: Path | None) -> None:
    if profile is not None:
        profile.unlink(missing_ok=True)


def domain_warning(env: dict[str, str] | None = None) -> str | None:
    """A line for a ROS_DOMAIN_ID over 101: its participants' UDP ports fall in Linux's
    ephemeral range, where any socket on the machine may hold one first, and then discovery
    can fail at random (the ROS 2 docs, "The ROS_DOMAIN_ID")."""
    text = (os.environ if env is None else env).get("ROS_DOMAIN_ID", "").strip()
    if not text.isdigit() or int(text) <= SAFE_DOMAINS:
        return None
    port = 7400 + 250 * int(text)
    return (f"warning: ROS_DOMAIN_ID {text} puts its ports at {port} and up, in Linux's "
            f"ephemeral range (32768-60999): discovery can fail at random; use 0-101")
