"""Self-play training as one compiled program: the run's config, the replay buffer, the
opponent pool, the choice of the output policy, the device mesh and the trainer itself."""
