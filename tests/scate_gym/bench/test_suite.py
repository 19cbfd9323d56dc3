"""Suite files: parsing, strict errors, jobs and selections."""

from __future__ import annotations

from pathlib import Path

import pytest

from scate_gym.bench.suite import Job, load_suite, parse_suite, suite_names
from scate_gym.methods import METHODS

BASE = {
    "name": "t",
    "vehicles": ["suv"],
    "scenes": ["scenario_1"],
    "methods": ["pure_pursuit"],
    "seeds": 2,
}


def test_shipped_suites_parse() -> None:
    paper = load_suite("paper")
    assert len(paper.jobs()) == 3 * 12 * (4 * 5 + 20 * 1)
    assert set(paper.methods) <= set(METHODS)
    keys = [j.key for j in paper.jobs()]
    assert len(set(keys)) == len(keys)
    random_jobs = [j for j in paper.jobs() if j.scene == "random"]
    assert {j.terrain_seed for j in random_jobs} == set(range(1_000_000, 1_000_020))
    assert {j.seed for j in random_jobs} == {0}  # random_seeds = 1
    assert paper.env_kwargs(random_jobs[0])["split"] == "test"
    assert paper.env_kwargs(random_jobs[0])["lidar"]["range_noise_std_m"] == pytest.approx(0.01)
    quick = load_suite("quick")
    assert 0 < len(quick.jobs()) < len(paper.jobs())
    for name in suite_names():  # every shipped ablation suite parses too
        assert load_suite(name).jobs(), name


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"colour": "red"}, "unknown key"),
        ({"methods": ["teleport"]}, "unknown method 'teleport'"),
        ({"vehicles": ["tank"]}, "vehicle 'tank'"),
        ({"scenes": ["scenario_9"]}, "scene 'scenario_9'"),
        ({"scenes": ["random"]}, "random_scenes"),
        ({"seeds": 0}, "seeds must be"),
        ({"seeds": [1, 1]}, "seeds must be"),
        ({"env": {"vehicle": "suv"}}, "must not set 'vehicle'"),
        ({"env": {"lidarr": "hdl32"}}, "unknown key 'lidarr'"),
        ({"sensor": {"range_noise": 0.1}}, "unknown key 'range_noise'"),
        ({"agents": {"mine": {"agent": "a:B"}}}, "not listed in 'methods'"),
        ({"methods": ["mine"], "agents": {"mine": {"agnet": "a:B"}}}, "unknown key"),
        ({"methods": ["pure_pursuit", "pure_pursuit"]}, "twice"),
        ({"random_seeds": 1}, "needs random_scenes"),
        ({"random_scenes": 2, "random_seeds": 3}, r"random_seeds must be an integer in 1\.\.2"),
    ],
)
def test_bad_suites_name_the_problem(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_suite({**BASE, **change})


def test_unknown_suite_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"known suites are .*paper"):
        load_suite("papr")


def test_custom_method_and_override() -> None:
    suite = parse_suite(
        {
            **BASE,
            "methods": ["scate", "mine"],
            "agents": {
                "scate": {"kwargs": {"smppi": {"num_samples": 64}}},
                "mine": {"agent": "my_pkg:Agent", "kwargs": {"k": 1}},
            },
        }
    )
    assert suite.methods["scate"].agent == METHODS["scate"].agent
    assert suite.methods["scate"].kwargs == {
        "policy": "scate",
        "profile": "paper",
        "smppi": {"num_samples": 64},
    }
    assert suite.methods["mine"].kwargs == {"k": 1}


def test_select_and_digest(tmp_path: Path) -> None:
    suite = parse_suite({**BASE, "vehicles": ["suv", "compact_car"], "seeds": 3})
    assert len(suite.jobs()) == 6
    picked = suite.select(vehicles=["suv"], seeds=2)
    assert [j.key for j in picked] == [
        "suv/scenario_1/pure_pursuit/0",
        "suv/scenario_1/pure_pursuit/1",
    ]
    with pytest.raises(ValueError, match="no method 'oracle'"):
        suite.select(methods=["oracle"])
    with pytest.raises(ValueError, match=r"--seeds must be in 1\.\.3"):
        suite.select(seeds=4)
    other = parse_suite({**BASE, "vehicles": ["suv", "compact_car"], "seeds": 2})
    assert other.digest() != suite.digest()
    same = parse_suite({**BASE, "vehicles": ["suv", "compact_car"], "seeds": 3, "description": "x"})
    assert same.digest() == suite.digest()


def test_random_seeds_run_fewer_seeds_per_terrain_and_keep_old_digests() -> None:
    base = {**BASE, "seeds": 3, "random_scenes": 2}
    everywhere = parse_suite(base)
    assert len(everywhere.jobs()) == (1 + 2) * 3
    one = parse_suite({**base, "random_seeds": 1})
    assert [j.key for j in one.jobs() if j.terrain_seed is not None] == [
        "suv/random@1000000/pure_pursuit/0",
        "suv/random@1000001/pure_pursuit/0",
    ]
    assert len([j for j in one.jobs() if j.terrain_seed is None]) == 3
    assert one.digest() != everywhere.digest()
    assert "random_seeds" not in everywhere.as_dict()  # suites without it keep their digest
    assert len(one.select(scenes=["random"], seeds=3)) == 2


def test_jobs_go_scene_by_scene_so_a_partial_run_is_balanced() -> None:
    suite = parse_suite(
        {
            "name": "order",
            "vehicles": ["compact_car", "suv"],
            "scenes": ["scenario_1"],
            "methods": ["pure_pursuit", "oracle"],
            "seeds": 1,
            "random_scenes": 3,
        }
    )
    keys = [j.key for j in suite.jobs()]
    assert keys[:4] == [
        "compact_car/scenario_1/pure_pursuit/0",
        "compact_car/scenario_1/oracle/0",
        "suv/scenario_1/pure_pursuit/0",
        "suv/scenario_1/oracle/0",
    ]
    # the first two random terrains are done for every vehicle and method before the third
    first = suite.jobs()[4:12]
    assert {j.terrain_seed for j in first} == {1000000, 1000001}
    assert {(j.vehicle, j.method) for j in first if j.terrain_seed == 1000001} == {
        (v, m) for v in ("compact_car", "suv") for m in ("pure_pursuit", "oracle")
    }


def test_scene_file_paths_get_their_stem_as_name(tmp_path: Path) -> None:
    from tests.scate_gym.bench.helpers import SMALL_SCENE

    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    suite = parse_suite({**BASE, "scenes": [str(scene)]})
    job = suite.jobs()[0]
    assert job == Job("suv", str(scene), None, "pure_pursuit", 0)
    assert job.key == "suv/small/pure_pursuit/0"
    assert suite.env_kwargs(job)["scene"] == str(scene)


def test_a_suite_chooses_the_cost_profile_per_method() -> None:
    base = {"name": "p", "vehicles": ["suv"], "scenes": ["scenario_1"], "seeds": 1}
    suite = parse_suite(
        {
            **base,
            "methods": ["scate", "oracle", "scate_nav"],
            "agents": {"scate": {"profile": "default"}, "oracle": {"profile": "paper"}},
        }
    )
    assert suite.methods["scate"].kwargs["profile"] == "default"
    assert suite.methods["oracle"].kwargs["profile"] == "paper"
    assert suite.methods["scate_nav"].kwargs["profile"] == "default"  # registered
    with pytest.raises(ValueError, match=r"profile 'fast' is not a cost profile.*'paper'"):
        parse_suite({**base, "methods": ["scate"], "agents": {"scate": {"profile": "fast"}}})
    with pytest.raises(ValueError, match="takes no cost profile"):
        parse_suite(
            {**base, "methods": ["pure_pursuit"], "agents": {"pure_pursuit": {"profile": "paper"}}}
        )
    with pytest.raises(ValueError, match="sets the profile twice"):
        parse_suite(
            {
                **base,
                "methods": ["scate"],
                "agents": {"scate": {"profile": "paper", "kwargs": {"profile": "default"}}},
            }
        )


RULE = {
    "id": "pp_vs_pp",
    "statement": "Pure pursuit succeeds more often than itself (never).",
    "scenes": ["scenario_1"],
    "a": {"method": "pure_pursuit", "vehicle": "suv"},
    "b": {"method": "pure_pursuit", "vehicle": "suv"},
    "tests": [{"metric": "success", "op": ">"}],
}


def test_two_procedural_tiers_expand_to_their_terrains_and_keys() -> None:
    from scate_gym.terrain_spec import load_scene

    suite = parse_suite(
        {
            **BASE,
            "seeds": 3,
            "random_scenes": 1,
            "random_seeds": 1,
            "procedural": [
                {"scene": "random_hard", "count": 2, "seeds": 2},
                {"scene": "random_easy", "count": 3},
            ],
        }
    )
    hard_lo, _ = load_scene("random_hard").test_seeds
    easy_lo, _ = load_scene("random_easy").test_seeds
    hard = [j for j in suite.jobs() if j.scene == "random_hard"]
    easy = [j for j in suite.jobs() if j.scene == "random_easy"]
    assert [j.key for j in hard] == [
        f"suv/random_hard@{t}/pure_pursuit/{s}" for t in (hard_lo, hard_lo + 1) for s in (0, 1)
    ]
    assert {(j.terrain_seed, j.seed) for j in easy} == {
        (easy_lo + k, s) for k in range(3) for s in range(3)
    }
    assert len([j for j in suite.jobs() if j.scene == "random"]) == 1  # random_seeds = 1
    assert len(suite.jobs()) == 3 + 1 + 4 + 9
    kwargs = suite.env_kwargs(hard[0])
    assert kwargs["scene"] == "random_hard" and kwargs["split"] == "test"
    tiers = suite.as_dict()["procedural"]
    assert [t["terrain_seeds"] for t in tiers] == [
        [hard_lo, hard_lo + 1],
        [easy_lo, easy_lo + 1, easy_lo + 2],
    ]
    assert len(suite.select(scenes=["random_easy"])) == 9
    # the recorded form (terrains listed) parses to the same suite without choosing again
    again = parse_suite({**BASE, **{k: v for k, v in suite.as_dict().items() if k != "methods"}})
    assert again.digest() == suite.digest()
    fewer = parse_suite({**BASE, "procedural": [{"scene": "random_hard", "count": 1}]})
    other = parse_suite(
        {**BASE, "procedural": [{"scene": "random_hard", "terrain_seeds": [hard_lo + 5]}]}
    )
    assert other.jobs()[-1].key == f"suv/random_hard@{hard_lo + 5}/pure_pursuit/1"
    assert other.digest() != fewer.digest()  # the terrains are part of the digest


@pytest.mark.parametrize(
    ("tier", "message"),
    [
        ({"scene": "scenario_1", "count": 2}, "fixed layout"),
        ({"scene": "random_hard", "count": 0}, r"count must be an integer in 1\.\.200"),
        ({"scene": "random_hard", "count": 201}, r"count must be an integer in 1\.\.200"),
        ({"scene": "random_hard"}, "count must be"),
        ({"scene": "random_nightmare", "count": 2}, "scene 'random_nightmare'"),
        ({"scene": "random_hard", "count": 2, "seeds": 3}, r"seeds must be an integer in 1\.\.2"),
        ({"scene": "random_hard", "count": 2, "solvable": "yes"}, "solvable must be"),
        ({"scene": "random_hard", "count": 2, "cout": 2}, r"unknown key\(s\) \['cout'\]"),
        ({"scene": "random_hard", "count": 2, "terrain_seeds": [0, 1]}, "test split"),
        ({"scene": "random", "count": 2}, "already in the suite"),
    ],
)
def test_bad_procedural_tiers_name_the_problem(tier: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_suite({**BASE, "random_scenes": 1, "procedural": [tier]})


def test_compare_and_findings_are_checked_carried_and_not_digested() -> None:
    from scate_gym.bench.suite import SUITES_DIR
    from scate_gym.config import load_toml

    for name in ("paper", "quick"):
        raw = load_toml(SUITES_DIR / f"{name}.toml")
        plain = {k: v for k, v in raw.items() if k not in ("compare", "findings")}
        judged = {**plain, "compare": {"reference": "oracle", "alpha": 0.01}, "findings": [RULE]}
        suite = parse_suite(judged)
        assert suite.digest() == parse_suite(plain).digest() == load_suite(name).digest()
        assert suite.as_dict()["findings"] == [RULE]
        assert suite.as_dict()["compare"] == {"reference": "oracle", "alpha": 0.01}
    assert "findings" not in parse_suite(BASE).as_dict()
    with pytest.raises(ValueError, match="alpha must be a number"):
        parse_suite({**BASE, "compare": {"alpha": 2.0}})
    with pytest.raises(ValueError, match="unknown key"):
        parse_suite({**BASE, "compare": {"refrence": "scate"}})
    with pytest.raises(ValueError, match="findings"):
        parse_suite({**BASE, "findings": [{**RULE, "tests": [{"metric": "success", "op": "~"}]}]})


def test_solvable_tier_asks_solvable_seeds_once_for_every_suite_vehicle(monkeypatch) -> None:
    import scate_gym.solvable

    calls = []

    def fake(scene, specs, split, n, **kwargs):
        calls.append((scene, [s.name for s in specs], split, n))
        return [5_000_003, 5_000_011][:n]

    monkeypatch.setattr(scate_gym.solvable, "solvable_seeds", fake)
    suite = parse_suite(
        {
            **BASE,
            "vehicles": ["suv", "compact_car"],
            "procedural": [{"scene": "random_hard", "count": 2, "solvable": True}],
        }
    )
    assert calls == []  # lazy: nothing labelled at parse time
    jobs = suite.jobs()
    assert {j.terrain_seed for j in jobs if j.scene == "random_hard"} == {5_000_003, 5_000_011}
    assert suite.as_dict()["procedural"][0]["terrain_seeds"] == [5_000_003, 5_000_011]
    suite.digest()
    assert calls == [("random_hard", ["suv", "compact_car"], "test", 2)]


def test_a_manifest_keeps_tiers_and_judging_tables() -> None:
    from scate_gym.bench.store import suite_from_manifest

    raw = {
        "name": "tiers",
        "vehicles": ["suv"],
        "scenes": ["scenario_1"],
        "methods": ["pure_pursuit", "scate"],
        "seeds": 2,
        "procedural": [{"scene": "random_hard", "count": 2, "seeds": 1}],
        "compare": {"reference": "scate", "alpha": 0.01},
        "findings": [
            {
                "id": "order",
                "statement": "s",
                "kind": "table_order",
                "table": "t.json",
                "metric": "auroc_gt",
                "order": ["scate", "nnpu"],
            }
        ],
    }
    suite = parse_suite(raw)
    back = suite_from_manifest({"suite": suite.as_dict()})
    assert back.digest() == suite.digest()
    assert back.as_dict()["procedural"] == suite.as_dict()["procedural"]
    assert back.as_dict()["compare"] == suite.as_dict()["compare"]
    assert back.as_dict()["findings"] == suite.as_dict()["findings"]
    # 1 vehicle x 2 methods x (1 scenario x 2 seeds + 2 terrains x 1 seed)
    assert len(back.jobs()) == 8
