"""rotenv.remote.server: two vector-env worker processes share one server."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rotenv
from helpers import SMALL, axis_action, make_env

#: slow: vector-env worker processes and a server
pytestmark = pytest.mark.slow


def _make_http_env(url):
    import rotenv as _r  # noqa: F401 - registers the id in the worker

    return gym.make(rotenv.ENV_ID, reconstructor="http", reconstructor_kwargs={"url": url}, num_objects=4, **SMALL)


def test_two_vector_env_workers_share_one_server(served):
    import functools

    srv = served()
    venv = gym.vector.AsyncVectorEnv([functools.partial(_make_http_env, srv.url)] * 2, context="spawn")
    try:
        _, vinfo = venv.reset(seed=[5, 6])
        acts = np.stack([axis_action("roll", 12), axis_action("yaw", -9)]).astype(np.float32)
        _, vrew, *_, vinfo = venv.step(acts)
    finally:
        venv.close()
    assert len(srv.clients) == 2  # two processes talked to the one server
    for w, seed in enumerate((5, 6)):
        env = make_env(reconstructor="oracle", num_objects=4)
        try:
            env.reset(seed=seed)
            _, r, *_, info = env.step(acts[w])
        finally:
            env.close()
        assert vrew[w] == r
        np.testing.assert_array_equal(vinfo["icp_c_deg"][w], info["icp_c_deg"])
        assert list(vinfo["errors"][w]) == list(info["errors"])
