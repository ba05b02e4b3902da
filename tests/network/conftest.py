"""Small networks written as the documented CSV pair (nodes.csv, segments.csv)."""

import pytest


def write_csv_network(folder, nodes, segments):
    """nodes: (name, x, y, z, bc, value, hd, po2) with bc "" for interior nodes; segments:
    (name, from, to, diameter); lengths and diameters in um."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "nodes.csv").write_text("name,x,y,z,bc,value,hd,po2\n" + "".join(
        ",".join(str(v) for v in row) + "\n" for row in nodes))
    (folder / "segments.csv").write_text("name,from,to,diameter\n" + "".join(
        ",".join(str(v) for v in row) + "\n" for row in segments))
    return folder / "segments.csv"


def case_text(segments_csv, extra=""):
    return (f'name = "net"\n[network]\npath = "{segments_csv}"\nnodes = '
            f'"{segments_csv.parent / "nodes.csv"}"\n{extra}')


@pytest.fixture
def write_network():
    return write_csv_network


@pytest.fixture
def case_of():
    """The raw case dict of a CSV network (plots off), with dotted overrides."""
    import tomllib

    from fvsolver.network import network_case_from_dict

    def make(segments_csv, overrides=None):
        raw = tomllib.loads(case_text(segments_csv))
        return network_case_from_dict(raw, {"output.plots": False, **(overrides or {})})

    return make


@pytest.fixture
def y_network(tmp_path):
    """A symmetric Y: one parent (20 um) into two equal daughters (14 um)."""
    nodes = [("in", 0, 0, 0, "flow", 10.0, 0.45, 95.0), ("j", 500, 0, 0, "", "", "", ""),
             ("a", 900, 300, 0, "pressure", 20.0, "", ""),
             ("b", 900, -300, 0, "pressure", 20.0, "", "")]
    segments = [("p", "in", "j", 20.0), ("da", "j", "a", 14.0), ("db", "j", "b", 14.0)]
    return write_csv_network(tmp_path / "y", nodes, segments)
