"""Truth apart from belief: what the world *is* reaches only the world and the simulated drivers.

No estimator, vision, planner, executor, recorder or mission module may import,
directly or through any chain of imports inside the repo, the world's truth
(``services.world.truth``), the camera's true optics (``services.world.lens``)
or the simulator itself (``services.world.core``).
"""

from __future__ import annotations

import pytest

from tests.importgraph import chain, closure, modules_under

TRUTH = {"services.world.truth", "services.world.lens", "services.world.core"}
BELIEF = ["services.karel_ekf", "services.humanoid_kf", "services.vision", "services.planner",
          "services.executor", "services.mission", "services.recorder", "shared"]


@pytest.mark.parametrize("package", BELIEF)
def test_belief_never_imports_truth(package):
    for module in modules_under(package):
        reach = closure(module)
        bad = TRUTH & set(reach)
        assert not bad, f"{module} reaches the world's truth: {chain(reach, sorted(bad)[0]) if bad else ''}"


def test_the_check_sees_a_real_import():
    """The sim camera driver does read the truth: the check must find it."""
    assert "services.world.lens" in closure("services.camera.render")
    assert "services.world.truth" in closure("services.camera.__main__")
