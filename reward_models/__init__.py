"""Reward-model training runs, evaluation, export bundles and active selection."""
