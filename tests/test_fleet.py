"""The fleet: each mode on two robots head-on, the scene loader's refusals, the record's file and
its verdict, and scenes written here by hand (not by the generators) where the default mode
never collides."""

import json
import zipfile

import numpy as np
import pytest

from cbf_lab.cli import main
from cbf_lab.errors import RecordError, ScenarioError
from cbf_lab.fleet import DEFAULT_MODE, MODES, FleetRecord, load_fleet, simulate_fleet
from cbf_lab.fleet.scene import fleet_from_mapping
from cbf_lab.fleet.simulate import fleet_params
from cbf_lab.verdict import COLLISION_TOL

pytestmark = pytest.mark.numbers

L = "[[-0.767, -0.767], [0.733, -0.767], [0.733, 0.033], [0.033, 0.033], [0.033, 0.733], [-0.767, 0.733]]"
L_PARTS = "[[-0.767, -0.767, 0.733, 0.033], [-0.767, -0.767, 0.033, 0.733]]"
SQUARE = "[[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]"


def robot(name, start, goal, dynamics="single_integrator", vertices=L, parts=L_PARTS):
    text = f'[[robots]]\nname = "{name}"\ndynamics = "{dynamics}"\nvertices = {vertices}\n'
    if parts:
        text += f"parts = {parts}\n"
    return text + f"start = {start}\ngoal = {goal}\n\n"


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def head_on(dynamics, t_max=25.0):
    return ('name = "head_on"\n' + f"t_max = {t_max}\n\n" + robot("a", "[-4.0, 0.0, 0.0]", "[4.0, 0.0]", dynamics)
            + robot("b", "[4.0, 0.0, 3.14159]", "[-4.0, 0.0]", dynamics))


@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
@pytest.mark.parametrize("mode", MODES)
def test_each_mode_on_two_robots_head_on_never_collides(tmp_path, mode, dynamics):
    rec = simulate_fleet(load_fleet(write(tmp_path, head_on(dynamics))), mode=mode)
    assert not rec.collided.any(), rec.summary()["collisions"]
    assert rec.rates()["safety"] == 1.0
    assert np.nanmin(rec.pair_clearance) > -COLLISION_TOL


def test_a_symmetric_head_on_swap_arrives_with_the_right_hand_rule_and_deadlocks_without(tmp_path):
    text = ('name = "squares_head_on"\nt_max = 25.0\n\n'
            + robot("a", "[-4.0, 0.0, 0.0]", "[4.0, 0.0]", vertices=SQUARE, parts=None)
            + robot("b", "[4.0, 0.0, 0.0]", "[-4.0, 0.0]", vertices=SQUARE, parts=None))
    fleet = load_fleet(write(tmp_path, text))
    assert simulate_fleet(fleet).reached.all()
    stuck = simulate_fleet(fleet, resolve="none")
    assert not stuck.reached.any() and not stuck.collided.any()


def test_a_run_is_the_same_bit_for_bit(tmp_path):
    fleet = load_fleet(write(tmp_path, head_on("unicycle", 8.0)))
    a, b = simulate_fleet(fleet), simulate_fleet(fleet)
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.controls, b.controls)
    assert np.array_equal(a.clearance, b.clearance, equal_nan=True)


# ------------------------------------------------------------------ the loader's refusals
GOOD = ('name = "ok"\n\n[[obstacles]]\nname = "post"\nshape = "circle"\ncenter = [0.0, 5.0]\nradius = 0.5\n\n'
        + robot("a", "[-4.0, 0.0, 0.0]", "[4.0, 0.0]") + robot("b", "[4.0, 0.0, 0.0]", "[-4.0, 0.0]"))


def test_the_good_scene_loads():
    fleet = fleet_from_mapping(__import__("tomllib").loads(GOOD), "ok.toml")
    assert fleet.n == 2 and fleet.t_max == 60.0 and len(fleet.obstacles) == 1


@pytest.mark.parametrize("old, new, key, value", [
    ('name = "b"', 'name = "b"\ncolour = "red"', "robots[1].colour", "red"),
    ('name = "ok"', 'name = "ok"\nhorizon = 3.0', "horizon", "3.0"),
    ("start = [4.0, 0.0, 0.0]", "start = [4.0, nan, 0.0]", "robots[1].start", "nan"),
    ("goal = [-4.0, 0.0]", "goal = [-4.0, inf]", "robots[1].goal", "inf"),
    ("goal = [-4.0, 0.0]", "goal = [-4.0]", "robots[1].goal", "-4.0"),
    ('dynamics = "single_integrator"\nvertices', 'dynamics = "bicycle"\nvertices', "robots[0].dynamics", "bicycle"),
    ('name = "ok"', 'name = "ok"\nt_max = -1.0', "t_max", "-1.0"),
    ('name = "ok"', 'name = "ok"\nt_max = nan', "t_max", "nan"),
    ('name = "b"', 'name = "a"', "robots[1].name", "a"),
    ("start = [4.0, 0.0, 0.0]", "start = [-3.5, 0.2, 0.0]", "robots[1].start", "-3.5"),
    ("goal = [-4.0, 0.0]", "goal = [0.0, 5.1]", "robots[1].goal", "5.1"),
    ("center = [0.0, 5.0]", "center = [4.0, 0.5]", "obstacles[0]", "post"),
])
def test_bad_scenes_are_refused_in_one_line_naming_file_key_and_value(tmp_path, old, new, key, value):
    assert old in GOOD
    text = GOOD.replace(old, new, 1) if old != 'name = "b"' else GOOD.replace(old, new)
    path = write(tmp_path, text, "bad.toml")
    with pytest.raises(ScenarioError) as err:
        load_fleet(path)
    message = str(err.value)
    assert "\n" not in message
    assert str(path) in message and f"'{key}'" in message and value in message


@pytest.mark.parametrize("vertices, parts, why", [
    ("[[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]]", None, "clockwise"),          # CW square
    ("[[-0.5, -0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, 0.5]]", None, "intersect"),          # a bow tie
    (L, "[[-0.767, -0.767, 0.733, 0.033]]", "union of the parts"),                        # one rectangle of two
    (L, "[[-0.767, -0.767, 0.733, 0.033], [-0.767, -0.767, 0.033, 0.9]]", "union of the parts"),
])
def test_bad_bodies_are_refused(tmp_path, vertices, parts, why):
    text = 'name = "bodies"\n' + robot("a", "[0.0, 0.0, 0.0]", "[3.0, 0.0]", vertices=vertices, parts=parts)
    path = write(tmp_path, text, "body.toml")
    with pytest.raises(ScenarioError) as err:
        load_fleet(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message and "robots[0]." in message
    assert why in message.lower() or why in message


def test_a_scene_without_robots_and_an_unknown_name_are_refused(tmp_path):
    with pytest.raises(ScenarioError, match="robots"):
        load_fleet(write(tmp_path, 'name = "empty"\n'))
    with pytest.raises(ScenarioError, match="swap8"):
        load_fleet("no_such_scene")


def test_the_shipped_scenes_load():
    for name, n in (("swap8", 8), ("doorway4", 4), ("random6", 6)):
        fleet = load_fleet(name)
        assert fleet.n == n
    assert {r.dynamics for r in load_fleet("random6").robots} == {"single_integrator", "unicycle"}


# ------------------------------------------------------------------ the record: verdict and file
def squares(x_b, x_c=None):
    """Two unit squares side by side (robot b's start at x_b), and a third one beside a wall."""
    text = ('name = "squares"\n\n[[obstacles]]\nname = "wall"\nshape = "rectangle"\ncenter = [0.0, 5.0]\n'
            'size = [4.0, 1.0]\n\n' + robot("a", "[0.0, 0.0, 0.0]", "[0.0, -3.0]", vertices=SQUARE, parts=None)
            + robot("b", f"[{x_b}, 0.0, 0.0]", "[3.0, -3.0]", vertices=SQUARE, parts=None)
            + robot("c", "[0.0, 3.0, 0.0]", "[-3.0, -3.0]", vertices=SQUARE, parts=None))
    return fleet_from_mapping(__import__("tomllib").loads(text), "squares.toml")


def hand_made(fleet, poses):
    K, N = poses.shape[:2]
    sets = fleet_params(fleet)
    return FleetRecord.from_run(fleet, DEFAULT_MODE, sets, 5.0, "rhr", 0.1, poses, np.zeros((K - 1, N, 2)),
                                np.zeros((K - 1, N)), np.zeros((K - 1, N)), np.zeros((K - 1, N)),
                                np.zeros((K, 1, 2)) + fleet.obstacles[0].position, np.full(N, 0.1))


def test_the_verdict_judges_every_robot_pair_and_robot_obstacle_pair():
    fleet = squares(1.5)
    poses = np.repeat(np.array([r.start for r in fleet.robots])[None], 4, axis=0)
    poses[1, 1, 0] = 0.7        # b overlaps a by 0.3 m at state 1
    poses[2:, 2, 1] = 4.2       # c overlaps the wall (y from 4.5) by 0.2 m from state 2
    rec = hand_made(fleet, poses)
    assert rec.outcome == ["collided", "collided", "collided"]
    assert rec.first_collision == [1, 1, 2]
    assert "b" in rec.collisions[0].message and "a" in rec.collisions[1].message
    assert "wall" in rec.collisions[2].message
    assert abs(rec.collisions[0].depth - 0.3) < 1e-9 and abs(rec.collisions[2].depth - 0.2) < 1e-9
    assert abs(rec.pair_clearance[1] + 0.3) < 1e-9
    assert rec.rates() == {"safety": 0.0, "arrival": 0.0, "success": 0.0}


@pytest.mark.parametrize("overlap, collided", [(0.5 * COLLISION_TOL, False), (2 * COLLISION_TOL, True)])
def test_a_touch_within_the_tolerance_is_not_a_collision(overlap, collided):
    fleet = squares(1.5)
    poses = np.repeat(np.array([r.start for r in fleet.robots])[None], 2, axis=0)
    poses[1, 1, 0] = 1.0 - overlap
    rec = hand_made(fleet, poses)
    assert bool(rec.collided[0]) is collided and bool(rec.collided[1]) is collided and not rec.collided[2]


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fleet_record")
    fleet = load_fleet(write(tmp, GOOD.replace('name = "ok"', 'name = "ok"\nt_max = 6.0')))
    rec = simulate_fleet(fleet)
    return rec, rec.save(tmp / "run")


def test_save_and_load_round_trip(saved):
    rec, path = saved
    back = FleetRecord.load(path)
    assert path.suffix == ".npz"
    for key in ("t", "poses", "controls", "vertices", "goals", "obstacle_position", "pair_clearance", "agent_time"):
        assert np.array_equal(getattr(back, key), getattr(rec, key), equal_nan=True), key
    assert np.array_equal(back.clearance, rec.clearance, equal_nan=True)
    assert back.outcome == rec.outcome and back.names == rec.names and back.params == rec.params
    assert back.summary() == rec.summary()


def rewrite(path, out, change):
    """A copy of a saved record with one member changed by ``change(name, array) -> array``."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    for k in list(arrays):
        arrays[k] = change(k, arrays[k])
    np.savez_compressed(out, **arrays)
    return out


def test_a_tampered_file_is_refused(saved, tmp_path):
    _, path = saved

    def hide(name, a):  # a collision written into the clearance, the stored outcome left "arrived"
        if name == "clearance":
            a = a.copy()
            a[2, 0, 1] = a[2, 1, 0] = -0.05
        return a

    with pytest.raises(RecordError, match="changed after it was written"):
        FleetRecord.load(rewrite(path, tmp_path / "tampered.npz", hide))

    def claim(name, a):
        if name == "meta":
            meta = json.loads(str(a))
            meta["outcome"][0] = "collided"
            a = np.array(json.dumps(meta))
        return a

    with pytest.raises(RecordError, match="disagree"):
        FleetRecord.load(rewrite(path, tmp_path / "claimed.npz", claim))

    def reshape(name, a):
        return a[:-1] if name == "controls" else a

    with pytest.raises(RecordError, match="controls"):
        FleetRecord.load(rewrite(path, tmp_path / "short.npz", reshape))
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:200])
    with pytest.raises(RecordError):
        FleetRecord.load(cut)
    with zipfile.ZipFile(tmp_path / "pickled.npz", "w") as zf:
        zf.writestr("meta.npy", b"not an array")
    with pytest.raises(RecordError):
        FleetRecord.load(tmp_path / "pickled.npz")


def test_the_cli_writes_record_animation_and_summary(tmp_path, capsys):
    scene = write(tmp_path, 'name = "ok"\nt_max = 10.0\n\n' + robot("a", "[-2.0, 0.0, 0.0]", "[2.0, 0.0]")
                  + robot("b", "[2.0, 4.0, 0.0]", "[-2.0, 4.0]"))
    assert main(["fleet", str(scene), "--out", str(tmp_path / "out")]) == 0
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"ok.npz", "ok.gif", "ok_summary.json"}
    summary = json.loads((tmp_path / "out" / "ok_summary.json").read_text())
    assert summary["success_rate"] == 1.0
    short = write(tmp_path, scene.read_text().replace('name = "ok"\nt_max = 10.0', 'name = "short"\nt_max = 0.5'),
                  "short.toml")
    assert main(["fleet", str(short), "--out", str(tmp_path / "out2"), "--no-animation"]) == 5
    assert "had not arrived" in capsys.readouterr().err
    assert main(["fleet", str(scene), "--out", str(tmp_path / "out3"), "--sensing", "7"]) == 2
    assert main(["fleet", str(scene), "--out", str(tmp_path / "out3"), "--mode", "bogus"]) == 2
    assert "is not a fleet mode" in capsys.readouterr().err
    assert not (tmp_path / "out3").exists()


# ------------------------------------------------------------------ scenes written here, by hand
CROSSROADS = ('name = "crossroads"\nt_max = 40.0\n\n'
              + robot("west", "[-7.0, 0.3, 0.4]", "[7.0, 0.3]") + robot("east", "[7.0, -0.3, 2.0]", "[-7.0, -0.3]")
              + robot("south", "[0.2, -7.0, -1.0]", "[0.2, 7.0]") + robot("north", "[-0.2, 7.0, 2.8]", "[-0.2, -7.0]")
              + robot("diag", "[-5.5, -5.5, 0.0]", "[5.5, 5.5]", "unicycle"))
CORRIDOR = ('name = "corridor"\nt_max = 40.0\n\n'
            '[[obstacles]]\nname = "south wall"\nshape = "rectangle"\ncenter = [0.0, -2.6]\nsize = [16.0, 1.0]\n\n'
            '[[obstacles]]\nname = "north wall"\nshape = "rectangle"\ncenter = [0.0, 2.6]\nsize = [16.0, 1.0]\n\n'
            + robot("left", "[-7.0, 0.0, 0.0]", "[7.0, 0.0]", "unicycle")
            + robot("right", "[7.0, 0.1, 3.1]", "[-7.0, 0.1]", "unicycle")
            + robot("slow", "[-3.0, -1.0, 0.0]", "[-3.0, 1.0]"))
MIXED = ('name = "mixed"\nt_max = 40.0\n\n'
         '[[obstacles]]\nname = "pillar"\nshape = "circle"\ncenter = [0.0, 0.0]\nradius = 0.8\n\n'
         '[[obstacles]]\nname = "cart"\nshape = "rectangle"\ncenter = [0.0, -4.0]\nsize = [1.0, 0.6]\nvelocity = [0.3, 0.0]\n\n'
         + robot("tri", "[-5.0, 1.0, 0.0]", "[5.0, -1.0]", vertices="[[-0.6, -0.5], [0.9, -0.3], [-0.2, 0.8]]", parts=None)
         + robot("box", "[5.0, 1.5, 0.5]", "[-5.0, -1.5]", vertices=SQUARE, parts=None)
         + robot("arrow", "[0.0, 5.0, -1.2]", "[0.0, -6.5]", "unicycle",
                 vertices="[[-0.8, -0.6], [0.9, 0.0], [-0.8, 0.6], [-0.3, 0.0]]", parts=None)
         + robot("ell", "[-4.0, -5.0, 1.0]", "[4.0, 5.0]"))


@pytest.mark.parametrize("text, arrive", [(CROSSROADS, True), (CORRIDOR, False), (MIXED, True)],
                         ids=["crossroads", "corridor", "mixed"])
def test_the_default_mode_never_collides_on_hand_written_scenes(tmp_path, text, arrive):
    rec = simulate_fleet(load_fleet(write(tmp_path, text)))
    assert rec.mode == DEFAULT_MODE
    assert not rec.collided.any(), rec.summary()["collisions"]
    assert np.nanmin(rec.clearance) > -COLLISION_TOL
    # liveness is not promised: the two unicycles of the corridor hold each other up (docs/results.md)
    if arrive:
        assert rec.reached.all(), rec.summary()
