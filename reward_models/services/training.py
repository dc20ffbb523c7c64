"""Old import path of the run services, for frontend/runs.py until its import moves to services.runs: then delete.

Starting and cancelling are in reward_models.services.runs, executing in
reward_models.services.execute, bundle paths in reward_models.services.bundles.
"""

from reward_models.services.runs import MIN_PREFERENCES, run_cancel, run_start, usable_preference_count

__all__ = ["MIN_PREFERENCES", "run_cancel", "run_start", "usable_preference_count"]
