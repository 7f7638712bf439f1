"""``toy``: a method defined outside the package — one folder (config + model) and one registry entry.

A linear map from the joint positions to the action, trained on single frames: the smallest method the
registry, the trainer and the evaluator can run end to end.
"""

from learning.policies.registry import Method
from tests.learning.policies.toy_method.model import ToyActorFactory, ToyPolicy

METHOD = Method(name="toy", summary="a linear joint-position-to-action map", levels={"low": ToyPolicy},
                actor=ToyActorFactory)
