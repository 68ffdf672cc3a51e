"""ROS-free simulation core: numpy, batch-first. Nothing here imports rclpy."""

from .actions import ActionSpace
from .channel import DownlinkChannel
from .config import load_scenario
from .config import Scenario
from .config import ScenarioError
from .env import BatchEnv
from .env import Observation
from .evaluation import evaluate_policy
from .evaluation import EvaluationResult
from .policies import Action
from .policies import PController
from .policies import RandomPolicy
from .policies import VelocityOracle

__all__ = [
    'Action', 'ActionSpace', 'BatchEnv', 'DownlinkChannel', 'EvaluationResult', 'Observation',
    'PController', 'RandomPolicy', 'Scenario', 'ScenarioError', 'VelocityOracle',
    'evaluate_policy', 'load_scenario',
]
