"""The Zenoh runtime shared by every service, one module per job (docs/architecture.md).

- ``session``: Zenoh configs, sessions, the in-process router;
- ``publish``: QoS presets and the Publisher;
- ``inputs``: the inputs a node's loop reads (latest value, FIFO, lockstep);
- ``pacing``: wall-clock pacing, tick statistics, Health counters;
- ``node``: the Node base of every service;
- ``service``: the command line and config of a service process;
- ``client``: what tools outside a Node use (control requests, liveliness, subscriptions).

Of the services' code, only this package imports ``zenoh``.
"""
