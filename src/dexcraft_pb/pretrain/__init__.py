"""Pretraining data for the floating Shadow hand (G2D-Pretrain): grasp sources, trajectories, the dataset folder.

Modules, by concept:

Grasps
    grasp_types: the 33 GRASP-taxonomy grasp types, named as Dexonomy's templates, with the paper's Table 10.
    grasp_record: :class:`~dexcraft_pb.pretrain.grasp_record.GraspRecord` and ``HandQpos``, the static grasp every
        source produces (quaternions xyzw).
    dexonomy: Dexonomy grasp files read into grasp records; dexonomy_fixture: small Dexonomy-format datasets.
    objects: procedural objects (kinds, proportions, meshes, surface samples, PyBullet bodies);
        object_meshes: the kinds' raw meshes; sdf: signed distances (analytic for numpy and torch, mesh, sampled).
    templates, hand_model, energy, synth: the built-in grasp synthesizer (type templates, the hand as the
        optimiser sees it, the energy, the optimisation and its key frames).

Trajectories
    trajectory_config: the per-trajectory settings; motion: pose arithmetic and time profiles;
    grasp_object: the object a trajectory simulates; placement: object, pedestal, start and end poses;
    planner: the OMPL approach planner; recorder: control steps and the stored per-step keys;
    attempt: one grasp turned into one filtered trajectory; renderer: point clouds re-rendered from stored frames.

The dataset
    folder: the folder's layout, file names, metadata and key docs; tasks: work units; workers: local and Ray
    workers; storage: the shard writer; generator: a generation job end to end; reader: ``PretrainDataset``;
    stats: ``dexcraft pretrain-data stats``.
"""
