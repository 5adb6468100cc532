"""A Ray cluster of a head and a worker node on this machine, one CPU each, bound to
127.0.0.1 only: the tests' cluster. Run as a program, it prints the head's address,
each node's address as Ray reports it and the process id of the worker node's raylet
(one line each), and keeps the cluster up until its standard input closes.

``ray start`` cannot make one: on Linux it rewrites ``--node-ip-address 127.0.0.1`` to
the host's network address, and with that rewrite turned off
(``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``) it refuses to add a second node. Ray's own
test cluster (``ray.cluster_utils.Cluster``) starts the same node processes without
that check. ``HOME`` should be a folder of the test's own: the cluster's token is made
there, where the drivers the test starts find it."""

from __future__ import annotations

import os
import sys

os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # before Ray is imported: its node is 127.0.0.1
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

from ray._private.ray_constants import PROCESS_TYPE_RAYLET  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402


def main() -> None:
    node = {"num_cpus": 1, "node_ip_address": "127.0.0.1"}
    cluster = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False})
    try:
        cluster.add_node(**node)
        print(cluster.address, flush=True)
        for address in sorted(n.node_ip_address for n in (cluster.head_node, *cluster.worker_nodes)):
            print(address, flush=True)
        (worker,) = cluster.worker_nodes
        print(worker.all_processes[PROCESS_TYPE_RAYLET][0].process.pid, flush=True)
        sys.stdin.read()
    finally:
        cluster.shutdown()


if __name__ == "__main__":
    main()
