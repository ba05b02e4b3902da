"""Writers and readers: VTK ImageData (pyvista), JSON and CSV results, PNG figures."""
