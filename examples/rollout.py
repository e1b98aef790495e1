"""Quick start: one episode of 8 drones swapping places, random actions.

Run:  python examples/rollout.py          (a full episode, T = 10, 200 steps)
      python examples/rollout.py --quick  (20 steps)
"""

import sys

from tsymp_env import DroneSwarmEnv

env = DroneSwarmEnv("room_swap", max_steps=20 if "--quick" in sys.argv else None)
observations, infos = env.reset(seed=0)
total_reward = 0.0
while env.agents:
    actions = {agent: env.action_space(agent).sample() for agent in env.agents}
    observations, rewards, terminations, truncations, infos = env.step(actions)
    total_reward += sum(rewards.values())
print(f"t = {env.time:.2f}: return {total_reward:.2f}, running cost {env.running_cost:.4f}, "
      f"collided now {sum(info['collided'] for info in infos.values())}")
