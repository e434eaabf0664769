"""Sub-swarms on several processes or machines (the optimisers over the network).

Takes: a coordinator's sessions and frames. Gives: each frame's best from sub-swarms on
worker daemons that share their bests as they go.

``protocol``: the wire format (JSON header + raw numpy buffers; nothing unpickled);
``cluster_config``: ``ClusterConfig``, the ``[cluster]`` table; ``settings``: ``Settings``,
every table of a settings file (the tracker's and ``[cluster]``) read in one call;
``compact``: observations, images and rigs on the wire; ``exchange``: ``ZmqExchange``, the
``swarmcap.swarm.Exchange`` of bests over PUB/SUB; ``security``: CURVE keys, the
allow-list, loopback rules; ``worker``: the ``swarmcap worker`` daemon; ``local``: daemons
started on this machine; ``coordinator``: the per-frame ``SubSwarmSet`` over worker daemons
that a ``Tracker`` drives (``Tracker(..., remote=on_workers([...]))``); ``cluster_run``:
whole takes on workers (``swarmcap track --workers``).
"""
from .cluster_config import ClusterConfig
from .coordinator import ClusterError, Coordinator, WorkerSet, on_workers
from .exchange import ExchangeStats, ZmqExchange
from .protocol import BestMessage, ProtocolError, decode, encode
from .settings import Settings

__all__ = ["BestMessage", "ClusterConfig", "ClusterError", "Coordinator", "ExchangeStats", "ProtocolError",
           "Settings", "WorkerSet", "ZmqExchange", "decode", "encode", "on_workers"]
