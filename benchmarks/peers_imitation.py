"""One run of the `imitation` library's BC or DAgger at the budget `bench_peers.py` gives; prints
one JSON line. Runs in the peers' own environment (imitation 1.0.1 pins gymnasium 0.29 and
stable-baselines3 2.2: `make bench-peers` builds it), so it imports nothing of dropdagger.

    python benchmarks/peers_imitation.py --algo bc|dagger --seed S --expert pendulum_sac.zip \
        [--rounds 10] [--episodes 3] [--passes 10] [--eval-seeds 10000 ... ]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import gymnasium as gym
import numpy as np
import torch

ENV, STEPS = "Pendulum-v1", 200


def evaluate(policy, seeds: list[int]) -> list[float]:
    """The policy's deterministic return from each of `seeds`' starts."""
    env = gym.make(ENV)
    returns = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


def main() -> None:
    from imitation.algorithms import bc
    from imitation.algorithms.dagger import SimpleDAggerTrainer
    from imitation.data import rollout
    from imitation.data.wrappers import RolloutInfoWrapper
    from imitation.util import logger as imitation_logger
    from imitation.util.util import make_vec_env
    from stable_baselines3 import SAC
    from stable_baselines3.common.policies import ActorCriticPolicy

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=("bc", "dagger"), required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--expert", required=True)
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--passes", type=int, default=10)
    parser.add_argument("--decay", type=float, default=0.63, help="beta_i = decay**i (the expert acts with it)")
    parser.add_argument("--eval-seeds", type=int, nargs="+", default=list(range(10_000, 10_010)))
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    space = gym.make(ENV)  # the zip's pickled spaces and buffers name numpy 2's modules: given here instead
    from stable_baselines3.sac.policies import SACPolicy

    unpickled = {"policy_class": SACPolicy, "observation_space": space.observation_space, "action_space": space.action_space,
                 "lr_schedule": lambda _: 3e-4, "replay_buffer_class": None, "train_freq": 1,
                 "_last_obs": None, "_last_episode_starts": None, "_last_original_obs": None, "ep_info_buffer": None,
                 "ep_success_buffer": None}
    expert = SAC.load(args.expert, device="cpu", custom_objects=unpickled).policy
    venv = make_vec_env(ENV, rng=rng, n_envs=1, post_wrappers=[lambda env, _: RolloutInfoWrapper(env)])
    policy = ActorCriticPolicy(venv.observation_space, venv.action_space, lr_schedule=lambda _: 1e-3,
                               net_arch=[64, 64, 32])
    quiet = imitation_logger.configure(folder=tempfile.mkdtemp(prefix="peers-log-"), format_strs=[])
    trainer = bc.BC(observation_space=venv.observation_space, action_space=venv.action_space, rng=rng, policy=policy,
                    batch_size=32, optimizer_kwargs={"lr": 1e-3}, l2_weight=1e-5, custom_logger=quiet)
    tic = time.perf_counter()
    if args.algo == "bc":  # the expert drives every round; BC on all its transitions so far
        trajectories = []
        for _ in range(args.rounds):
            trajectories += rollout.rollout(expert, venv, rollout.make_sample_until(min_episodes=args.episodes), rng=rng)
            trainer.set_demonstrations(rollout.flatten_trajectories(trajectories))
            trainer.train(n_epochs=args.passes, progress_bar=False)
    else:
        with tempfile.TemporaryDirectory() as scratch:
            dagger = SimpleDAggerTrainer(venv=venv, scratch_dir=scratch, expert_policy=expert, bc_trainer=trainer,
                                         rng=rng, beta_schedule=lambda round_: args.decay ** round_,
                                         custom_logger=quiet)
            dagger.train(args.rounds * args.episodes * STEPS, rollout_round_min_episodes=args.episodes,
                         rollout_round_min_timesteps=args.episodes * STEPS,
                         bc_train_kwargs={"n_epochs": args.passes, "progress_bar": False})
    wall = time.perf_counter() - tic
    final = evaluate(trainer.policy, args.eval_seeds)
    print(json.dumps({"algo": args.algo, "seed": args.seed, "wall": wall, "final": float(np.mean(final)),
                      "expert": float(np.mean(evaluate(expert, args.eval_seeds)))}))


if __name__ == "__main__":
    main()
