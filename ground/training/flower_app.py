"""Flower apps of the federated DQN for Flower's deployment engine (``flwr run``).

A Flower app project points its ``[tool.flwr.app.components]`` here::

    serverapp = "ground.training.flower_app:server_app"
    clientapp = "ground.training.flower_app:client_app"

Each SuperNode must be started with ``--node-config "partition-id=K"`` (K = 0, 1, ...):
it selects the client's private part of the greenhouse (``FedConfig.regions``). The
configuration is the paper's preset (``FedConfig()``); the server does not evaluate,
``python -m ground federated --engine flower`` is the simulated, evaluated twin of it.
Needs the optional extra: ``pip install 'epuck-fleet[flower]'``.
"""

from ground.training.federated import FedConfig, flower_apps

server_app, client_app = flower_apps(FedConfig())
