"""Playing episodes: the rollout, the per-worker session, the durable store, shards, merge, launch, replay."""
