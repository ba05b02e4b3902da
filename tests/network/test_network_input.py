"""Bad networks through the command line: exit 2, one line naming the line or element,
no traceback, nothing written."""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # through the command line: the full suite

SEGMENTS = [(1, 5, 1, 2, 20.0), (2, 5, 2, 3, 14.0), (3, 5, 2, 4, 14.0)]
NODES = [(1, 0, 0, 0), (2, 500, 0, 0), (3, 900, 300, 0), (4, 900, -300, 0)]
BOUNDARY = [(1, 2, 10.0, 0.45, 95.0), (3, 0, 20.0, 0.45, 95.0), (4, 0, 20.0, 0.45, 95.0)]


def secomb(segments=SEGMENTS, nodes=NODES, boundary=BOUNDARY):
    head = ["a test network", "1000 1000 10 box", "10 10 1 tissue points", "100. outer",
            "150. max length", "4 max per node", f"{len(segments)} total number of segments",
            "SegName Type StartNode EndNode Diam Flow Hd"]
    lines = head + [" ".join(str(v) for v in s) + " 0 0 *" for s in segments]
    lines += [f"{len(nodes)} number of nodes", "Name x y z"]
    lines += [" ".join(str(v) for v in n) + " *" for n in nodes]
    lines += [f"{len(boundary)} total number of boundary nodes", "Node Bctype Value HD PO2"]
    lines += [" ".join(str(v) for v in b) + " *" for b in boundary]
    return "\n".join(lines) + "\n"


def _refused(root, tmp_path, text, words, extra=()):
    (tmp_path / "net.dat").write_text(text)
    (tmp_path / "case.toml").write_text('name = "bad"\n[network]\npath = "net.dat"\n')
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "fvsolver", "network", str(tmp_path /
                        "case.toml"), "--out", str(out), *extra], cwd=root,
                       capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert not out.exists()
    return lines[0]


def test_the_good_test_network_runs(root, tmp_path):
    (tmp_path / "net.dat").write_text(secomb())
    (tmp_path / "case.toml").write_text('name = "ok"\n[network]\npath = "net.dat"\n'
                                        "[output]\nplots = false\nvtk = false\n")
    r = subprocess.run([sys.executable, "-m", "fvsolver", "network", str(tmp_path /
                        "case.toml"), "--out", str(tmp_path / "out"), "--quiet"], cwd=root,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "segments.csv").exists()


BAD = {
    "dangling": (dict(segments=SEGMENTS[:2] + [(3, 5, 2, 99, 14.0)]),
                 ["segment 3", "line 11", "node 99", "does not have"]),
    "zero diameter": (dict(segments=SEGMENTS[:2] + [(3, 5, 2, 4, 0.0)]),
                      ["segment 3", "line 11", "diameter 0"]),
    "negative diameter": (dict(segments=[(1, 5, 1, 2, -20.0)] + SEGMENTS[1:]),
                          ["segment 1", "line 9", "diameter -2e-05"]),
    "duplicate node": (dict(nodes=NODES[:3] + [(3, 900, -300, 0)]),
                       ["node 3 is defined twice", "line 16 and line 17"]),
    "duplicate segment": (dict(segments=SEGMENTS[:2] + [(2, 5, 2, 4, 14.0)]),
                          ["segment 2 is defined twice"]),
    "no pressure": (dict(boundary=[(1, 2, 10.0, 0.45, 95), (3, 2, -5.0, 0.45, 95),
                                   (4, 2, -5.0, 0.45, 95)]), ["no pressure condition"]),
    "disconnected": (dict(segments=SEGMENTS + [(4, 5, 5, 6, 10.0)],
                          nodes=NODES + [(5, 0, 900, 0), (6, 300, 900, 0)]),
                     ["disconnected pieces", "segment 4", "no pressure condition"]),
    "units mm": (dict(segments=[(i, t, a, b, d / 1000) for i, t, a, b, d in SEGMENTS]),
                 ["median diameter", "units", "1e3"]),
    "units m": (dict(segments=[(i, t, a, b, d / 1e6) for i, t, a, b, d in SEGMENTS]),
                ["median diameter", "1e3 or 1e6"]),
    "coordinates in m": (dict(nodes=[(n, x * 1e-6, y * 1e-6, z) for n, x, y, z in NODES]),
                         ["diameters long", "same units"]),
    "inner boundary": (dict(boundary=BOUNDARY + [(2, 0, 15.0, 0.45, 95)]),
                       ["boundary node 2", "joins 3 segments"]),
    "bad hd": (dict(boundary=[(1, 2, 10.0, 1.5, 95.0)] + BOUNDARY[1:]),
               ["node 1", "inflow HD 1.5"]),
}


@pytest.mark.parametrize("what", BAD)
def test_a_bad_network_is_refused_naming_where(root, tmp_path, what):
    change, words = BAD[what]
    _refused(root, tmp_path, secomb(**change), ["network.path", *words])


def test_a_line_that_is_not_numbers_is_named(root, tmp_path):
    text = secomb().replace("2 5 2 3 14.0 0 0 *", "2 5 2 three 14.0 0 0 *")
    _refused(root, tmp_path, text, ["net.dat line 10", "5 numbers"])


def test_a_truncated_file_is_named(root, tmp_path):
    text = "\n".join(secomb().splitlines()[:12]) + "\n"
    _refused(root, tmp_path, text, ["net.dat", "says"])


def test_a_missing_file_and_a_bad_key_are_named(root, tmp_path):
    _refused(root, tmp_path, secomb(), ["rheology.viscosity", "must be one of"],
             ["--set", 'rheology.viscosity="thick"'])
    _refused(root, tmp_path, secomb(), ["network.path", "file not found", "nowhere.dat"],
             ["--set", 'network.path="nowhere.dat"'])
