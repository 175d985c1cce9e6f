"""The top-view renderer: frames of its own-size offscreen buffer against the model's, and the model left as it was."""
import mujoco
import numpy as np
import pytest
import torch

from bbhgg.envs import make_env
from bbhgg.envs.render import TopViewRenderer


def _states(task, n=6, steps=4):
    env = make_env(task, n, seed=3)
    gen = torch.Generator().manual_seed(0)
    td, out = env.reset(), []
    for _ in range(steps):
        td["action"] = torch.rand(n, 4, generator=gen) * 2 - 1
        td = env.step(td)["next"]
        out.append((env._qpos.copy(), env._mocap_pos.copy()))
    return env, out


@pytest.mark.parametrize("task", ["FetchMovingObstacle", "FetchSlideObstacle"])
@pytest.mark.parametrize("full", [False, True])
def test_own_buffer_gives_the_frames_of_the_model_buffer(task, full):
    env, states = _states(task)
    model = env.model
    before = (model.vis.global_.offwidth, model.vis.global_.offheight)
    own = TopViewRenderer(model, 64, 64, full=full)
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == before == (1024, 1024)
    reference = TopViewRenderer(model, 64, 64, full=full)
    reference._renderer.close()
    reference._renderer = mujoco.Renderer(model, 64, 64)      # drawing into the model's 1024 x 1024 buffer
    own_ctx, ref_ctx = own._renderer._mjr_context, reference._renderer._mjr_context
    assert (own_ctx.offWidth, own_ctx.offHeight) == (64, 64) and (ref_ctx.offWidth, ref_ctx.offHeight) == (1024, 1024)
    for qpos, mocap in states:
        a, b = own.render(qpos, mocap), reference.render(qpos, mocap)
        assert a.shape == (6, 64, 64, 3) and a.std() > 0
        np.testing.assert_array_equal(a, b)
    own.close(), reference.close()


def test_renderers_of_other_sizes_share_a_model():
    """A 64-pixel and a 256-pixel renderer of one model, each in its own buffer, both draw (the larger after the
    smaller was made: the model's buffer size is not left at the smaller one's)."""
    env, states = _states("FetchMovingObstacle", n=2, steps=1)
    small, large = TopViewRenderer(env.model, 64, 64), TopViewRenderer(env.model, 256, 256, full=True)
    qpos, mocap = states[0]
    assert small.render(qpos, mocap).shape == (2, 64, 64, 3)
    assert large.render(qpos, mocap).shape == (2, 256, 256, 3)
    assert env.render_scene(size=300).shape == (2, 300, 300, 3)
    small.close(), large.close()
