"""torch DQN ("DeepP"): network, replay buffer, trainer, checkpoint I/O, policy."""
