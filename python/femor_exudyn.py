"""Load a reduced body written by ``femor export --format exudyn`` into an Exudyn system.

    import exudyn as exu, femor_exudyn
    SC = exu.SystemContainer(); mbs = SC.AddSystem()
    body = femor_exudyn.load("body.h5", mbs, gravity=[0, 0, -9.81])

The file holds Exudyn's own terms (``ObjectFFRFreducedOrder``: reduced mass, stiffness and
damping of the elastic coordinates, mode basis and reference positions of the exported
nodes, the FFRF mass invariants, surface triangles), so the body is built by Exudyn's
``ObjectFFRFreducedOrderInterface`` without the full FE matrices. Needs numpy and h5py
(and exudyn to build the body). The layout is in femor's docs/hdf5-layout.md.
"""

import json

import numpy as np

FORMAT = "femor-exudyn-body"

# the arrays Exudyn's ObjectFFRFreducedOrderInterface keeps (SetWithDictionary's names)
_INTERFACE = [
    "modeBasis", "massMatrixReduced", "stiffnessMatrixReduced", "xRef", "inertiaLocal", "Mtt", "chiU",
    "mPsiTildePsi", "mPsiTildePsiTilde", "mPhitTPsi", "mPhitTPsiTilde", "mXRefTildePsi", "mXRefTildePsiTilde",
]


def read(path):
    """The file's arrays (dict of numpy arrays) and attributes (dict), checked for the format."""
    import h5py

    with h5py.File(path, "r") as f:
        fmt = f.attrs.get("format")
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        if fmt != FORMAT:
            raise ValueError(f"{path}: format {fmt!r}, expected {FORMAT!r} (write it with femor export --format exudyn)")
        attrs = json.loads(f.attrs["attrs"])
        arrays = {name: f[name][()] for name in f.keys()}
    return arrays, attrs


class Body:
    """A loaded body: Exudyn item indices and the map from FE node ids to mesh node indices."""

    def __init__(self, arrays, attrs, interface, items):
        self.arrays = arrays
        self.attrs = attrs
        self.interface = interface
        self.object = items["oFFRFreducedOrder"]
        self.rigid_node = items["nRigidBody"]
        self.modal_node = items["nGenericODE2"]
        self.gravity_load = items["loadGravity"]
        self.node_ids = arrays["nodeIds"].astype(np.int64)
        self.frequencies_hz = arrays["frequencies_hz"]
        # marker nodes of 6-DOF nodes have id 0 (markerNodeOf names their node)
        self._index = {int(n): i for i, n in enumerate(self.node_ids) if n > 0}

    def mesh_nodes(self, fe_node_ids):
        """Indices into the body's mesh nodes of FE node ids (an error names a missing one)."""
        try:
            return [self._index[int(n)] for n in fe_node_ids]
        except KeyError as e:
            raise KeyError(f"FE node {e.args[0]} is not among the exported nodes (add it with --node-ids or --markers)")

    def marker_nodes(self, name):
        """Mesh node indices of a marker set written by the export (``--markers``, and
        ``node<ID>`` for each 6-DOF node such as a ``femor couple`` reference node)."""
        key = "marker_" + name
        if key not in self.arrays:
            raise KeyError(f"the file has no marker {name!r}; it has {self.attrs.get('markers', [])}")
        return [int(i) for i in self.arrays[key]]

    def add_rigid_marker(self, mbs, name):
        """A MarkerSuperElementRigid on a marker set, its nodes weighted equally (an RBE3-like average)."""
        import exudyn.itemInterface as eii

        nodes = self.marker_nodes(name)
        w = [1.0 / len(nodes)] * len(nodes)
        return mbs.AddMarker(eii.MarkerSuperElementRigid(bodyNumber=self.object, meshNodeNumbers=nodes, weightingFactors=w))


def load(path, mbs, position=(0, 0, 0), rotation=None, velocity=(0, 0, 0), angular_velocity=(0, 0, 0),
         gravity=(0, 0, 0), color=(0.1, 0.9, 0.1, 1.0), name="", node_type="NodeType.RotationEulerParameters"):
    """Adds the body of a femor Exudyn export to ``mbs`` and returns a :class:`Body`.

    ``position`` and ``rotation`` (3 x 3) place the body frame, whose origin is the export's
    reference point; the floating frame carries the rigid-body motion, the modal node the
    elastic coordinates. The file's modal damping becomes the object's damping matrix.
    """
    import exudyn as exu
    import exudyn.itemInterface as eii
    from exudyn.FEM import ObjectFFRFreducedOrderInterface

    arrays, attrs = read(path)
    n_modes, n_nodes = int(attrs["nModes"]), int(attrs["nNodes"])
    rot = 4 if node_type == "NodeType.RotationEulerParameters" else 3
    data = {k: np.array(arrays[k], dtype=float) for k in _INTERFACE}
    data["xRef"] = data["xRef"].reshape(-1)
    data["chiUtilde"] = np.array([[0, -data["chiU"][2], data["chiU"][1]],
                                  [data["chiU"][2], 0, -data["chiU"][0]],
                                  [-data["chiU"][1], data["chiU"][0], 0]])
    data["totalMass"] = float(arrays["totalMass"])
    data["trigList"] = arrays["trigList"].astype(np.int64).reshape(-1, 3).tolist()
    data["postProcessingModes"] = {}
    data["infoList"] = np.array([n_modes, n_nodes, 3, rot, 3 + rot, 3 + rot + n_modes])
    data["rigidBodyNodeType"] = node_type
    cms = ObjectFFRFreducedOrderInterface()
    cms.SetWithDictionary(data)
    cms.massMatrixFFRFreduced = np.zeros((cms.nODE2FFRFreduced, cms.nODE2FFRFreduced))
    cms.massMatrixFFRFreduced[0:3, 0:3] = cms.Mtt
    cms.massMatrixFFRFreduced[cms.nODE2rigid:, cms.nODE2rigid:] = cms.massMatrixReduced
    items = cms.AddObjectFFRFreducedOrder(
        mbs, positionRef=list(position), initialVelocity=list(velocity),
        rotationMatrixRef=[] if rotation is None else np.array(rotation),
        initialAngularVelocity=list(angular_velocity), gravity=list(gravity), color=list(color), name=name)
    de = np.array(arrays["dampingMatrixReduced"], dtype=float)
    if np.any(de != 0):
        mc = exu.MatrixContainer()
        mc.SetWithDenseMatrix(de, useDenseMatrix=False)
        mbs.SetObjectParameter(items["oFFRFreducedOrder"], "dampingMatrixReduced", mc)
    del eii
    return Body(arrays, attrs, cms, items)
