"""Reward-model run models."""
