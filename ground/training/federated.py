"""Federated DQN (paper 001_*): clients train locally, the server averages (FedAvg).

    python -m ground federated                       # the paper's set-up, in-process engine
    python -m ground federated --engine flower       # the same clients on Flower's simulation

Each client owns a private environment (by default its own half of the greenhouse: the
west client starts only in the west columns, the east client only in the east ones; the
map and the charger are the same), its own replay buffer, exploration schedule, optimiser
state and random generator; none of it leaves the client. Each round:

1. the server sends the global parameters to every client;
2. each client loads them into its online network and runs ``episodes_per_round``
   epsilon-greedy episodes, one DQN update per move (uniform replay, max target: the
   paper's DQN); it copies its online net into its own target net every 100 of its
   episodes, as the paper does (the target net is local state);
3. each client returns only its parameters and its number of new transitions n_k;
4. the server sets theta = sum_k n_k theta_k / sum_k n_k (FedAvg weighted by samples;
   the paper says "the average of all theta_i", which equals this when the clients
   collect equal numbers of samples).

The paper's preset: 2 clients, MLP 2-64-64-4 with ReLU, Adam lr 0.003, gamma 0.9,
epsilon 1 -> 0.1, 1500 episodes per client. The paper does not say how many rounds; we
use 150 rounds of 10 episodes: with each client seeing only its half of the greenhouse,
long rounds let the two local models drift apart between averagings. Measured here: 15
rounds of 100 episodes (target copied from the global model each round) gave a global
test success of 1.0, 0.91 and 0.41 for seeds 2, 1 and 3; 150 rounds of 10 with each
client's own target copy every 100 episodes gave 1.0 and 1.0 (seeds 1 and 2), every test
start on a shortest path. Our other interpretations: the client keeps its Adam moments between rounds (local state,
like its buffer);
epsilon decays linearly over the first 30 % of each client's episodes; the global model
is tested after every round from every free cell of the whole greenhouse.

The Flower engine (``flwr``, optional extra ``flower``) wraps the very same
``DQNClient`` in a ``NumPyClient`` and runs Flower's FedAvg strategy in its offline
simulation. Flower creates client objects afresh every round, so a client's private state
(buffer, networks, optimiser, generators, env) is pickled into the node's
``context.state`` after each round and restored before the next -- it stays on the
node, as in a real deployment. With the same seeds both engines give the same global
model within floating-point tolerance (Flower's FedAvg sums in float32, ours in float64;
measured: 10 rounds x 10 episodes, largest parameter difference 2.1e-5, the same test
success 0.872 from both engines).

On separate machines (Flower's deployment engine) the apps of ``ground/training/flower_app.py``
(built by ``flower_apps``) run unchanged: ``flower-superlink`` on the server, one
``flower-supernode --superlink SERVER:9092 --node-config "partition-id=K"`` per client
machine, then ``flwr run``; see the README.
"""

from __future__ import annotations

import pickle
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ground.training.replay_buffer import ReplayBuffer
from ground.training.dqn import Learner, evaluate, linear_schedule
from ground.training.skeleton import RunDir, parse_command, progress_bar, pyplot, save_figure
from models.errors import ConfigError


@dataclass
class FedConfig:
    scenario: str = "greenhouse"
    """scenario whose grid and first charger the clients train on"""
    clients: int = 2
    """number of clients"""
    regions: str = "west,east"
    """each client's private start region (all, west, east), comma separated, cycled over the clients"""
    rounds: int = 150
    """communication rounds (the paper does not give their number)"""
    episodes_per_round: int = 10
    """local episodes per client per round (paper: 1500 episodes per client in all)"""
    target_update_episodes: int = 100
    """a client copies its online net into its target net every this many local episodes (paper: 100)"""
    seed: int = 2
    """seed of the global initialisation and of every client (client k uses seed * 1000 + k)"""
    hidden: str = "64,64"
    """hidden widths of the MLP (paper: 2-64-64-4)"""
    learning_rate: float = 0.003
    """Adam learning rate (paper: 0.003)"""
    gamma: float = 0.9
    """discount factor (paper: 0.9)"""
    buffer_size: int = 10_000
    """each client's replay capacity"""
    batch_size: int = 64
    """minibatch size"""
    start_e: float = 1.0
    """initial epsilon (paper: 1)"""
    end_e: float = 0.1
    """final epsilon (paper: 0.1)"""
    exploration_fraction: float = 0.3
    """fraction of a client's episodes over which epsilon decays"""
    learning_starts: int = 200
    """transitions a client collects before its first update"""
    collision_ends: bool = False
    """in training, does a collision end the episode? (tests always count it a failure)"""
    engine: str = "inprocess"
    """inprocess (default) or flower (needs the optional extra: pip install 'epuck-fleet[flower]')"""
    out_dir: str = "runs"
    """directory for run folders"""
    run_name: str = ""
    """run folder name (default: fedavg-ENGINE-sSEED)"""
    progress: bool = True
    """show a progress bar"""

    @property
    def hidden_sizes(self) -> tuple[int, ...]:
        try:
            return tuple(int(h) for h in self.hidden.split(","))
        except ValueError:
            raise ConfigError(f"--hidden must be comma-separated integers, got {self.hidden!r}") from None

    def region_of(self, client: int) -> str:
        regions = [r.strip() for r in self.regions.split(",") if r.strip()]
        for r in regions:
            if r not in ("all", "west", "east"):
                raise ConfigError(f"--regions: unknown region {r!r}; use all, west or east")
        return regions[client % len(regions)]


# ----------------------------------------------------------------------------- FedAvg


def fedavg(results: Sequence[tuple[list[np.ndarray], int]]) -> list[np.ndarray]:
    """Average parameter lists weighted by their sample counts n_k."""
    if not results:
        raise ConfigError("FedAvg needs at least one client result")
    total = sum(n for _, n in results)
    if total <= 0:
        raise ConfigError("FedAvg needs a positive total number of samples")
    return [sum(params[i].astype(np.float64) * (n / total) for params, n in results).astype(results[0][0][i].dtype)
            for i in range(len(results[0][0]))]


def get_parameters(module: Any) -> list[np.ndarray]:
    return [p.detach().cpu().numpy().copy() for p in module.state_dict().values()]


def set_parameters(module: Any, params: list[np.ndarray]) -> None:
    import torch

    keys = list(module.state_dict().keys())
    module.load_state_dict({k: torch.as_tensor(np.asarray(v)) for k, v in zip(keys, params)}, strict=True)


# ----------------------------------------------------------------------------- the client


class DQNClient:
    """One federated client: private env, buffer, optimiser, rng; trains from global params."""

    def __init__(self, cid: int, config: FedConfig) -> None:
        import torch

        from twin.gridenv import make_paper2_vec

        self.cid = cid
        self.config = config
        self.seed = config.seed * 1000 + cid
        self.region = config.region_of(cid)
        torch.manual_seed(self.seed)
        self.env = make_paper2_vec(1, seed=self.seed, scenario=config.scenario, region=self.region,
                                   collision_ends=config.collision_ends)
        obs_dim = self.env.single_observation_space.shape[0]
        self.learner = Learner(obs_dim, self.env.n_actions, config.hidden_sizes, config.learning_rate, config.gamma,
                               double=False, max_grad_norm=10.0)
        self.rng = np.random.default_rng(self.seed)
        self.buffer = ReplayBuffer(config.buffer_size, obs_dim, self.rng)
        self.obs, _ = self.env.reset(seed=self.seed)
        self.episodes = 0
        self.last_target_copy = 0
        self.total_episodes = config.rounds * config.episodes_per_round

    def fit(self, global_params: list[np.ndarray]) -> tuple[list[np.ndarray], int, dict[str, float]]:
        """One round of local training; returns (parameters, new transitions, metrics)."""
        import torch

        torch.manual_seed(self.seed + 7919 * self.episodes)
        set_parameters(self.learner.q, global_params)
        if self.episodes == 0:
            self.learner.sync_target()
        c = self.config
        samples = successes = 0
        losses = []
        returns = []
        ep_return = 0.0
        start_episodes = self.episodes
        while self.episodes - start_episodes < c.episodes_per_round:
            epsilon = linear_schedule(c.start_e, c.end_e, c.exploration_fraction, self.episodes / self.total_episodes)
            action = self.learner.act(self.obs, epsilon, self.rng)
            next_obs, reward, term, trunc, info = self.env.step(action)
            real_next = info["final_obs"] if (term[0] or trunc[0]) else next_obs
            self.buffer.add(self.obs, action, reward, real_next, term.astype(np.float32))
            self.obs = next_obs
            samples += 1
            ep_return += float(reward[0])
            if term[0] or trunc[0]:
                self.episodes += 1
                successes += int(info["is_success"][0])
                returns.append(ep_return)
                ep_return = 0.0
                if self.episodes - self.last_target_copy >= c.target_update_episodes:
                    self.learner.sync_target()
                    self.last_target_copy = self.episodes
            if len(self.buffer) >= c.learning_starts:
                loss, _ = self.learner.update(self.buffer.sample(c.batch_size))
                losses.append(loss)
        metrics = {"samples": float(samples), "train_success": successes / c.episodes_per_round, "cid": float(self.cid),
                   "mean_return": float(np.mean(returns)), "loss": float(np.mean(losses)) if losses else float("nan")}
        return get_parameters(self.learner.q), samples, metrics


# ----------------------------------------------------------------------------- engines


def initial_parameters(config: FedConfig) -> list[np.ndarray]:
    import torch

    from models.networks import QNetwork

    torch.manual_seed(config.seed)
    return get_parameters(QNetwork(2, 4, config.hidden_sizes))


def run_inprocess(config: FedConfig, on_round: Any = None) -> list[np.ndarray]:
    clients = [DQNClient(k, config) for k in range(config.clients)]
    params = initial_parameters(config)
    for rnd in range(config.rounds):
        results = [client.fit(params) for client in clients]
        params = fedavg([(p, n) for p, n, _ in results])
        if on_round:
            on_round(rnd, params, [m for _, _, m in results])
    return params


STATE_KEY = "epuck-dqn-client"  # where a Flower node keeps its client's pickled private state


def flower_apps(config: FedConfig, on_round: Any = None, history: dict | None = None) -> tuple[Any, Any]:
    """(ServerApp, ClientApp) of the federated DQN on Flower, for simulation or deployment.

    ``history["params"]`` receives the global parameters after every round.
    """
    try:
        import flwr  # noqa: F401
        from flwr.client import ClientApp, NumPyClient
        from flwr.common import ConfigRecord, Context, ndarrays_to_parameters, parameters_to_ndarrays
        from flwr.server import ServerApp, ServerAppComponents, ServerConfig
        from flwr.server.strategy import FedAvg
    except ImportError as error:
        raise ConfigError(f"the flower engine needs flwr: pip install 'epuck-fleet[flower]' ({error})") from None

    class FlowerDQNClient(NumPyClient):
        """Flower's view of a ``DQNClient``; its private state lives in the node's ``context.state``."""

        def __init__(self, context: Context) -> None:
            self.node_context = context
            cid = int(context.node_config["partition-id"])
            stored = context.state[STATE_KEY] if STATE_KEY in context.state else None
            self.client = pickle.loads(stored["pickle"]) if stored else DQNClient(cid, config)

        def fit(self, parameters, fl_config):
            params, samples, metrics = self.client.fit([np.asarray(p) for p in parameters])
            self.node_context.state[STATE_KEY] = ConfigRecord({"pickle": pickle.dumps(self.client)})
            return params, samples, metrics

    def client_fn(context: Context):
        return FlowerDQNClient(context).to_client()

    history = {} if history is None else history
    history["params"] = initial_parameters(config)

    class RecordingFedAvg(FedAvg):
        def aggregate_fit(self, server_round, results, failures):
            if failures:
                raise ConfigError(f"Flower round {server_round}: {len(failures)} client(s) failed: {failures[0]!r}")
            # Order results by client id so that floating-point sums run in the in-process order.
            results = sorted(results, key=lambda r: int(r[1].metrics["cid"]))
            aggregated, metrics = super().aggregate_fit(server_round, results, failures)
            history["params"] = parameters_to_ndarrays(aggregated)
            if on_round:
                on_round(server_round - 1, history["params"], [dict(r[1].metrics) for r in results])
            return aggregated, metrics

    def server_fn(context: Context):
        strategy = RecordingFedAvg(fraction_fit=1.0, fraction_evaluate=0.0, min_fit_clients=config.clients,
                                   min_available_clients=config.clients,
                                   initial_parameters=ndarrays_to_parameters(history["params"]))
        return ServerAppComponents(strategy=strategy, config=ServerConfig(num_rounds=config.rounds))

    return ServerApp(server_fn=server_fn), ClientApp(client_fn=client_fn)


def run_flower(config: FedConfig, on_round: Any = None) -> list[np.ndarray]:
    """The same clients on Flower's offline simulation (FedAvg weighted by samples)."""
    history: dict[str, Any] = {}
    server_app, client_app = flower_apps(config, on_round, history)
    from flwr.simulation import run_simulation

    run_simulation(server_app=server_app, client_app=client_app, num_supernodes=config.clients,
                   backend_config={"client_resources": {"num_cpus": 1}, "init_args": {"num_cpus": 1}})
    return history["params"]


# ----------------------------------------------------------------------------- the run


def run(config: FedConfig, command: str = "") -> dict[str, Any]:
    """Train, test the global model after every round, save a checkpoint; returns the summary."""
    import torch

    from models.networks import QNetwork
    from models.observation import paper2_spec
    from twin.gridenv import make_paper2_eval

    torch.set_num_threads(1)  # no global seed: the initial model and every client seed their own
    if config.engine not in ("inprocess", "flower"):
        raise ConfigError(f"--engine must be inprocess or flower, got {config.engine!r}")
    command = command or "python -m ground federated"
    run_dir = RunDir(config.out_dir, config.run_name or f"fedavg-{config.engine}-s{config.seed}", config, command=command)
    test_env = make_paper2_eval(scenario=config.scenario)
    net = QNetwork(2, 4, config.hidden_sizes)
    rounds: list[dict[str, Any]] = []
    bar = progress_bar(config.rounds, "round", f"FedAvg {config.engine}", config.progress)
    start = time.time()

    def on_round(rnd: int, params: list[np.ndarray], client_metrics: list[dict]) -> None:
        set_parameters(net, params)
        result = evaluate(lambda x: net(torch.as_tensor(x, dtype=torch.float32)).detach().numpy(), test_env, 0)
        row = {"round": rnd + 1, "episodes_per_client": (rnd + 1) * config.episodes_per_round, **result,
               "clients": client_metrics, "wall_s": time.time() - start}
        rounds.append(row)
        bar.update(1)
        bar.set_postfix(test_success=f"{result['success_rate']:.2f}")

    params = (run_inprocess if config.engine == "inprocess" else run_flower)(config, on_round)
    bar.close()
    set_parameters(net, params)
    final = rounds[-1] if rounds else {}
    spec = paper2_spec(*test_env.shape)
    run_dir.save("model.pt", {"architecture": net.architecture(), "state_dict": net.state_dict(), "obs_spec": spec.to_dict(),
                              "config": asdict(config), "algo": "fedavg-dqn", "command": command, "seed": config.seed,
                              "metrics": {k: v for k, v in final.items() if k != "clients"}})
    np.save(run_dir.path / "reference_obs.npy", test_env.reset(seed=0)[0][:8])
    np.save(run_dir.path / "global_params.npy", np.concatenate([p.ravel() for p in params]))
    run_dir.write_json("rounds.json", rounds, indent=1, default=float)
    summary = {"algo": "fedavg-dqn", "engine": config.engine, "seed": config.seed, "command": command,
               "rounds": config.rounds, "clients": config.clients, "wall_s": time.time() - start,
               "final_eval": {k: v for k, v in final.items() if k != "clients"}, "run_dir": str(run_dir.path),
               "test": {"success_rate": final.get("success_rate"), "optimal_rate": final.get("optimal_rate")}}
    run_dir.write_json("summary.json", summary, default=float)
    _plot(run_dir.path, rounds)
    return summary


def _plot(run_dir: Path, rounds: list[dict]) -> None:
    if not rounds:
        return
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    x = [r["episodes_per_client"] for r in rounds]
    axes[0].plot(x, [r["success_rate"] for r in rounds], "o-", label="global model, test (all starts)")
    for k in range(len(rounds[0]["clients"])):
        axes[0].plot(x, [r["clients"][k]["train_success"] for r in rounds], ".--", label=f"client {k} training")
        axes[1].plot(x, [r["clients"][k]["mean_return"] for r in rounds], ".--", label=f"client {k}")
    axes[0].set(xlabel="episodes per client", ylabel="success rate", ylim=(-0.02, 1.02))
    axes[1].set(xlabel="episodes per client", ylabel="mean episode return")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    save_figure(fig, run_dir / "curves.png")


def main(argv: list[str]) -> int:
    config, command = parse_command(
        FedConfig, argv, "python -m ground federated",
        "Federated DQN on the greenhouse (paper 001): each client trains on its own private part of the map with "
        "its own replay buffer; only parameters go to the server, which averages them weighted by samples "
        "(FedAvg). Engines: in-process (default) or Flower's offline simulation. Export the result with "
        "`python -m ground export --checkpoint RUN/model.pt --out models/onnx/NAME.onnx`.",
    )
    summary = run(config, command)
    test = summary["final_eval"]
    print(f"FedAvg ({config.engine}, {config.clients} clients, {config.rounds} rounds) in {summary['wall_s']:.0f} s: "
          f"global model test success {test.get('success_rate', float('nan')):.3f}, "
          f"on a shortest path {test.get('optimal_rate', float('nan')):.3f}; run in {summary['run_dir']}")
    return 0
