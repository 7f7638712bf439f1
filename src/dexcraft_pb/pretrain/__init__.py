"""Pretraining data for the floating Shadow hand (G2D-Pretrain).

Modules:
    grasp_types: the 33 GRASP-taxonomy grasp types, named as Dexonomy's templates, with the paper's Table 10.
    dexonomy: Dexonomy grasp files read into :class:`~dexcraft_pb.pretrain.dexonomy.GraspRecord` (quaternions
        xyzw), and a writer for small Dexonomy-format fixtures.
    objects: procedural objects (meshes, surface samples, signed distances, PyBullet bodies) for the built-in
        grasp synthesizer.
"""
