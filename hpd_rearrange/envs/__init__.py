"""The benchmark environments: ManiSkill tasks on Fetch, their gymnasium wrapper, the multi-task vector env.

Importing this package registers the five tasks with gymnasium (HPDRearrange-v0, HPDNavigate-v0,
HPDPick-v0, HPDPlace-v0, HPDOpen-v0).
"""

from .config import SUBSKILLS, TASK_NAMES, EnvConfig
from .gym_env import make_env
from .tasks import TASK_CLASSES, TASK_ENV_IDS
from .vector import MultiTaskVecEnv, make_vector_env

__all__ = ["EnvConfig", "MultiTaskVecEnv", "SUBSKILLS", "TASK_CLASSES", "TASK_ENV_IDS", "TASK_NAMES", "make_env",
           "make_vector_env"]
