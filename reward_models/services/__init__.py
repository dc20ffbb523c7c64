"""Write-side logic of reward_models, split by sub-domain."""
