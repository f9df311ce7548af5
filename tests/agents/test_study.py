"""rotenv.agents.study: the study's pipelines are the product of its choices."""
from __future__ import annotations


def test_study_pipelines_are_the_product_of_its_choices():
    """(geometric, prior_bias) x (gt, sensor) depth and (learned upright, learned augmented) x (gt, learned)
    depth, each x (one-stage, icp): 16 distinct pipelines, each with GAR and the MDE metrics on, the pose stage
    only where named, the user's env kwargs passed through; the demo suite is its three one-stage pipelines."""
    from rotenv.agents.study import StudyConfig

    plan = StudyConfig(width=160, height=120, num_objects=3, env_kwargs={"render_profile": "fast"}).pipelines()
    names = [n for n, _ in plan]
    assert len(set(names)) == 16
    combos = {(kw["reconstructor"], kw["reconstructor_kwargs"].get("weights"), kw.get("pose_stage"), kw["depth"])
              for _, kw in plan}
    assert combos == ({(r, None, p, d) for r in ("geometric", "prior_bias") for p in (None, "icp") for d in ("gt", "sensor")}
                      | {("learned", w, p, d) for w in (None, "augmented") for p in (None, "icp") for d in ("gt", "learned")})
    demo = StudyConfig(suite="demo").pipelines()
    assert [n for n, _ in demo] == ["gt-geometric", "gt-learned", "learned-learned"]
    assert all("pose_stage" not in kw and kw["gar"] for _, kw in demo)
    for name, kw in plan:
        assert kw["gar"] and kw["mde_metrics"] and (kw["width"], kw["height"], kw["num_objects"]) == (160, 120, 3)
        assert kw["render_profile"] == "fast" and name.startswith(kw["depth"]) and name.endswith("-icp") == ("pose_stage" in kw)
        if kw["reconstructor"] == "prior_bias":
            assert kw["reconstructor_kwargs"] == {"alpha": 0.5}
