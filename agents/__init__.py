"""Agents that act on meso_gym environments (planner, PPO, baselines)."""
