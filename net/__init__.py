"""Sub-swarms on several processes or machines (the optimisers over the network).

Takes: a coordinator's sessions and frames. Gives: each frame's best from sub-swarms on
worker daemons that share their bests as they go.

``protocol``: the wire format (JSON header + raw numpy buffers; nothing unpickled);
``compact``: observations, images and rigs on the wire; ``exchange``: ``ZmqExchange``, the
``swarmcap.swarm.Exchange`` of bests over PUB/SUB; ``security``: CURVE keys, the
allow-list, loopback rules; ``worker``: the ``swarmcap worker`` daemon; ``local``: daemons
started on this machine; ``coordinator``: the per-frame ``SubSwarmSet`` over worker daemons
that a ``Tracker`` drives (``Tracker(..., remote=on_workers([...]))``); ``cluster_run``:
whole takes on workers (``swarmcap track --workers``).
"""
from .coordinator import ClusterError, Coordinator, WorkerSet, on_workers
from .exchange import ExchangeStats, ZmqExchange
from .protocol import BestMessage, ProtocolError, decode, encode

__all__ = ["BestMessage", "ClusterError", "Coordinator", "ExchangeStats", "ProtocolError", "WorkerSet",
           "ZmqExchange", "decode", "encode", "on_workers"]
