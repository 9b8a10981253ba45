"""Outputs of a run (docs/output.md): VTK frames and .pvd, checkpoints, CSV series, PNG images.

Generic: nothing here knows about a particular case.  ``pyotm.output.render`` is not imported
here, since it loads VTK's OpenGL backend; import it where a PNG is wanted.
"""

from pyotm.output.checkpoint import (CheckpointError, find_checkpoint, load_checkpoint,
                                     save_checkpoint, save_distributed_checkpoint)
from pyotm.output.rundir import (RunDirectory, RunDirectoryExists, RunDirectoryInUse,
                                 atomic_path, atomic_write, open_run_dir, prepare_run_dir,
                                 setup_run_log)
from pyotm.output.series import CsvSeries, read_csv_series
from pyotm.output.vtk import (FrameWriter, PvdSeries, material_point_fields, node_fields,
                              read_frame, read_pvd, write_material_points, write_nodes,
                              write_points, write_pvtu)

__all__ = ["CheckpointError", "CsvSeries", "FrameWriter", "PvdSeries", "RunDirectory",
           "RunDirectoryExists", "RunDirectoryInUse", "open_run_dir",
           "atomic_path", "atomic_write", "find_checkpoint", "load_checkpoint",
           "material_point_fields", "node_fields", "prepare_run_dir", "read_csv_series",
           "read_frame", "read_pvd", "save_checkpoint", "save_distributed_checkpoint",
           "setup_run_log", "write_material_points", "write_nodes", "write_points", "write_pvtu"]
