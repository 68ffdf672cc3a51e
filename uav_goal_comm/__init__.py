"""uav_goal_comm: goal-oriented UAV communication for target tracking (ROS 2 Jazzy + DQN)."""

__version__ = '0.1.0'


def _register_gymnasium_env() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is only needed for the Gymnasium env
        return
    if 'UavGoalComm-v0' not in gymnasium.registry:
        gymnasium.register(id='UavGoalComm-v0',
                           entry_point='uav_goal_comm.core.gym_env:UavGoalCommEnv',
                           vector_entry_point='uav_goal_comm.core.gym_vector_env:make_vector',
                           max_episode_steps=None)


_register_gymnasium_env()
