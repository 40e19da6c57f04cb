import cv2
import pytest

from agent.cli import main

SMALL = "place: {size: 24.0, density: 0.5}\ncollect: {episode_minutes: 0.1}\n"


def run(capsys, *argv):
    try:
        rc = main(list(argv))
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_line_error(err, *words):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("ving: error:"), err
    for w in words:
        assert w in lines[0], err


@pytest.fixture
def small(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    return str(p)


def test_unknown_place(capsys, tmp_path):
    rc, _, err = run(
        capsys, "collect", "--site", str(tmp_path / "s"), "--place", "mars", "--minutes", "1"
    )
    assert rc == 2
    one_line_error(err, "unknown place 'mars'", "park")
    assert not (tmp_path / "s").exists()


def test_missing_site(capsys, tmp_path):
    rc, _, err = run(capsys, "episodes", "--site", str(tmp_path / "nowhere"))
    assert rc == 2
    one_line_error(err, "no site at")


def test_bad_config_key_names_the_key(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim:\n  robot:\n    max_sped: 3.0\n")
    rc, _, err = run(
        capsys, "collect", "--site", str(tmp_path / "s"), "--place", "park", "--config", str(bad)
    )
    assert rc == 2
    one_line_error(err, "sim.robot", "max_sped")
    bad.write_text("sim: [oops\n")
    rc, _, err = run(capsys, "sim", "show", "--place", "park", "--config", str(bad))
    assert rc == 2
    one_line_error(err, "not valid YAML", "line")
    rc, _, err = run(
        capsys, "sim", "show", "--place", "park", "--config", str(tmp_path / "missing.yaml")
    )
    assert rc == 2
    one_line_error(err, "cannot read config")
    for key, value, choices in (
        ("geometry_method", "sonar", "essential, compass"),
        ("localization", "gps", "prior, filter"),
    ):  # a value a known key does not take: the key, the value and the choices
        bad.write_text(f"nav:\n  {key}: {value}\n")
        rc, _, err = run(capsys, "sim", "show", "--place", "park", "--config", str(bad))
        assert rc == 2
        one_line_error(err, key, value, choices)
    for text, words in (  # mining: a batch must keep room for its windows
        ("train: {lookalike_matches: 15, lookalike_pairs: 64}", ("lookalike_pairs", "quarter")),
        ("train: {anchor_batches: 1.5}", ("anchor_batches", "[0, 1]")),
        ("sim: {camera: {projection: fish}}", ("projection", "fish", "pinhole, fisheye")),
        ("sim: {camera: {projection: fisheye}}", ("train.camera_projection", "170")),
        ("sim: {camera: {fisheye_hfov: 200}}", ("fisheye_hfov", "(0, 170]")),
        ("learner: {scheduling: realtime}", ("scheduling", "realtime", "idle, normal")),
        ("graph: {trips: some}", ("trips", "some", "all, reached, none")),
        ("eval: {season: summer}", ("season", "summer", "drawn, explored")),
    ):
        bad.write_text(text + "\n")
        rc, _, err = run(capsys, "sim", "show", "--place", "park", "--config", str(bad))
        assert rc == 2
        one_line_error(err, *words)


def test_unwritable_site_directory(capsys, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    rc, _, err = run(
        capsys, "collect", "--site", str(blocker / "site"), "--place", "park", "--minutes", "0.1"
    )
    assert rc == 2
    one_line_error(err, "cannot write site directory")
    assert blocker.read_text() == "not a directory"


def test_argparse_errors_are_one_line_too(capsys):
    rc, _, err = run(capsys, "collect", "--place", "park")
    assert rc == 2
    one_line_error(err, "--site")
    rc, _, err = run(capsys, "collect", "--site", "x", "--place", "park", "--minutes", "-3")
    assert rc == 2
    one_line_error(err, "--minutes")


def test_corrupt_index_keeps_the_file(capsys, tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.db").write_bytes(b"garbage" * 50)
    rc, _, err = run(capsys, "episodes", "--site", str(site))
    assert rc == 2
    one_line_error(err, "not a readable SQLite")
    assert (site / "index.db").read_bytes() == b"garbage" * 50


def test_sim_show_writes_a_picture(capsys, tmp_path):
    out = tmp_path / "park.png"
    rc, stdout, _ = run(capsys, "sim", "show", "--place", "park", "--seed", "3", "--out", str(out))
    assert rc == 0 and str(out) in stdout
    img = cv2.imread(str(out))
    assert img.shape[0] > 400 and img.shape[1] > 1000
    assert img.std() > 20  # a picture, not a blank
    rc, _, err = run(
        capsys, "sim", "show", "--place", "park", "--out", str(tmp_path / "no" / "dir.png")
    )
    assert rc == 2
    one_line_error(err, "no directory")


def test_collect_then_list(capsys, tmp_path, small):
    site = str(tmp_path / "site")
    rc, out, _ = run(
        capsys,
        "collect",
        "--site",
        site,
        "--place",
        "park",
        "--minutes",
        "0.2",
        "--driver",
        "random",
        "--config",
        small,
        "--quiet",
    )
    assert rc == 0, out
    assert "saved 2 episode(s)" in out and "index.db" in out
    rc, out, _ = run(capsys, "episodes", "--site", site)
    assert rc == 0
    assert out.count("explore") == 2 and "random" in out and "2 episode(s), 60 frames" in out
    rc, out, _ = run(capsys, "episodes", "--site", site, "--kind", "patrol")
    assert rc == 0 and "no episodes" in out
    # the site is for park: another place is refused, nothing is written
    rc, _, err = run(
        capsys, "collect", "--site", site, "--place", "urban", "--minutes", "0.1", "--config", small
    )
    assert rc == 2
    one_line_error(err, "is for place 'park'")


def test_generalization_refuses_bad_places_and_variants(capsys, tmp_path):
    out = str(tmp_path / "out")
    rc, _, err = run(capsys, "eval", "--generalization", "--places", "mars", "--out", out)
    assert rc == 2
    one_line_error(err, "unknown place 'mars'")
    rc, _, err = run(capsys, "eval", "--generalization", "--variants", "ViNG-Magic", "--out", out)
    assert rc == 2
    one_line_error(err, "unknown variant 'ViNG-Magic'", "ViNG-Finetune")
    rc, _, err = run(capsys, "eval", "--generalization", "--minutes", "0", "--out", out)
    assert rc == 2
    one_line_error(err, "--minutes must be positive")
    assert not (tmp_path / "out").exists()  # refused before anything was made
