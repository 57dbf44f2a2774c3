"""The retasking network's settings: the `retask_net` section of config/learners.yaml.

Read with the project's schema (bee_sim.schema), so a bad value is a one-line ConfigError
naming the file and the key. The claim rule the net's scores meet is the world's
(`retask.adopt_threshold` of bee_sim.config).
"""

from __future__ import annotations

from bee_sim.schema import ConfigError, schema, spec

SECTION = "retask_net"


@schema
class RetaskNetConfig:
    embed_dim: int = spec(4, 65536)
    heads: int = spec(1, 1024)
    lr: float = spec(0.0, 1.0, lo_open=True)
    l2: float = spec(0.0, None)
    epochs: int = spec(1, 10**6)
    batch: int = spec(1, 10**7)
    label_scenarios: int = spec(1, 10**6)
    label_margin: float = spec(0.0, None)
    path_scale: float = spec(0.0, None, lo_open=True)
    unreachable_detour: float = spec(0.0, None)
    urgent_above: float = spec(0.0, 1.0)
    seed: int = spec(0, 2**63 - 1)

    def check(self, source: str) -> None:
        if self.embed_dim % self.heads:
            raise ConfigError(f"{source}: {SECTION}.heads: must divide {SECTION}.embed_dim="
                              f"{self.embed_dim}, got {self.heads}")
