"""Bad input ends in a LAMMPS error whose message names the problem — never a crash or a hang."""
import pytest

from conftest import expect_error

from pyrotsph.particles import sphere
from pyrotsph.engine.sph_setup import setup_sph


def base(lmp, tmp_path, pair=None, materials=None, integrate=None):
    p = sphere(100.0, 200, 2700.0)
    setup_sph(lmp, p, [-300] * 3, [300] * 3, pair=pair, materials=materials, integrate=integrate,
              datafile=str(tmp_path / "s.data"))




@pytest.mark.parametrize("cmd,words", [
    ("pair_style rotsph/solid bogus 1", ["unknown keyword", "bogus"]),
    ("pair_style rotsph/solid av 1.5", ["missing its value"]),
    ("pair_style rotsph/solid av -1 2", ["av alpha and beta"]),
    ("pair_style rotsph/solid energy exact", ["unknown energy scheme", "exact"]),
    ("pair_style rotsph/solid hgrow 0.5", ["hgrow"]),
    ("pair_style rotsph/solid hgrow 1.5e16", ["hgrow"]),    # tests/test_fuzz.py: a reach that overflowed LAMMPS's buffers
    ("pair_style rotsph/solid balsara yes av off", ["balsara"]),
    ("pair_style rotsph/solid strength maybe", ["maybe"]),
    ("pair_style rotsph/solid shear_pairs intact", ["unknown shear_pairs", "intact", "body, all"]),
    ("pair_style rotsph/solid shear_pairs", ["shear_pairs", "missing its value"]),
    ("pair_style rotsph/solid correction_fallback svd", ["unknown correction_fallback", "svd"]),
    ("pair_style rotsph/solid damage_h flaw", ["unknown damage_h", "flaw", "initial, current"]),
    ("pair_style rotsph/solid evolve_h sometimes", ["sometimes"]),
    ("pair_style rotsph/solid hooke_rotation 2", ["2"]),
])
def test_pair_style_errors(lmp, tmp_path, cmd, words):
    base(lmp, tmp_path)
    expect_error(lmp, cmd, *words)


@pytest.mark.parametrize("args,words", [
    ("granite", ["unknown material", "granite"]),
    ("basalt rho0 -2700", ["rho0", "positive"]),
    ("basalt shear", ["shear", "missing its value"]),
    ("basalt colour red", ["unknown keyword", "colour"]),
    ("basalt eos vdw", ["unknown eos", "vdw"]),
    ("basalt rheology mohr", ["unknown rheology", "mohr"]),
    ("basalt weibull_m -9", ["weibull_m"]),
    ("basalt u_iv 2e7 u_cv 1e7", ["u_cv", "u_iv"]),
    ("basalt yield abc", ["abc"]),
    ("idealgas gamma 0.9", ["gamma"]),
])
def test_material_errors(lmp, tmp_path, args, words):
    base(lmp, tmp_path)
    expect_error(lmp, f"pair_coeff * * {args}", *words)


def test_material_not_defined(lmp, tmp_path):
    p = sphere(100.0, 200, 2700.0)
    p.type[::2] = 2
    setup_sph(lmp, p, [-300] * 3, [300] * 3, materials={1: ("basalt", {})},
              datafile=str(tmp_path / "s.data"))
    expect_error(lmp, "run 1", "type 2", "no material")


@pytest.mark.parametrize("args,words", [
    ("scheme rk4", ["unknown scheme", "rk4"]),
    ("courant -0.1", ["courant"]),
    ("cd_group target", ["cd_group", "target"]),
    ("scale T 1", ["unknown scale quantity", "T"]),
    ("dtmin 1 dtmax 0.1", ["dtmin", "dtmax"]),
    ("wobble", ["unknown keyword", "wobble"]),
    ("divergence -0.005", ["divergence", ">= 0", "-0.005"]),
    ("divergence", ["divergence", "missing its value"]),
    ("reneighbor sometimes", ["unknown reneighbor", "sometimes", "relative, absolute"]),
    ("reneighbor", ["reneighbor", "missing its value"]),
    ("hstop 1.5", ["hstop", "[0, 1]", "1.5"]),
    ("hstop", ["hstop", "missing its value"]),
])
def test_integrator_errors(lmp, tmp_path, args, words):
    base(lmp, tmp_path)
    expect_error(lmp, f"fix bad all rotsph/integrate {args}", *words)


def test_damage_h_initial_needs_the_flaw_time_h(lmp, tmp_path):
    # flaws restored without the h at assignment (an old data file): named, with the way out
    base(lmp, tmp_path)
    lmp.command("fix oldflaws all property/atom i_nflaws d_eps_min d_eps_max")
    lmp.command("set group all i_nflaws 1")
    expect_error(lmp, "run 1", "damage_h initial", "d_h_flaw", "damage_h current")


def test_newton_on_is_refused(lmp, tmp_path):
    base(lmp, tmp_path)
    lmp.command("newton on off")
    expect_error(lmp, "run 1", "newton off")


def test_compatible_needs_leapfrog(lmp, tmp_path):
    base(lmp, tmp_path, pair={"energy": "compatible"})
    expect_error(lmp, "run 1", "compatible", "leapfrog")


def test_unstable_run_stops_with_a_clear_message(lmp, tmp_path):
    # an explosive state: the adaptive step collapses below dtmin and the run stops, naming it
    base(lmp, tmp_path, integrate={"dtmin": 1e-3})
    lmp.command("set group all d_e 1e9")
    expect_error(lmp, "run 50", "dtmin", "unstable")


def test_nonfinite_state_is_reported(lmp, tmp_path):
    base(lmp, tmp_path)
    ids = lmp.numpy.extract_atom("id")
    e = lmp.numpy.extract_atom("d_e")  # a writable view of the per-atom array
    e[list(ids).index(7)] = float("nan")
    expect_error(lmp, "run 5", "atom 7", "not finite")


def test_python_formatters_reject_injection():
    from pyrotsph.engine.lmp import num, path_arg, word

    with pytest.raises(ValueError, match="material"):
        word("basalt\nshell rm -rf /", "material")
    with pytest.raises(ValueError, match="datafile"):
        path_arg("a b; shell ls", "datafile")
    with pytest.raises(ValueError, match="skin"):
        num(float("nan"), "skin")
    with pytest.raises(ValueError, match="skin"):
        num("1 ; shell ls", "skin")


@pytest.mark.parametrize("args,words", [
    ("time 10 omega 1 2", ["rotsph/stabilize", "omega", "needs 3"]),
    ("time 10 start -1", ["rotsph/stabilize", "start"]),
    ("time 10 start inf", ["rotsph/stabilize", "start"]),
    ("delta 0.1", ["rotsph/stabilize", "missing 'time T'"]),
])
def test_stabilize_errors(lmp, tmp_path, args, words):
    base(lmp, tmp_path)
    expect_error(lmp, f"fix bad all rotsph/stabilize {args}", *words)
