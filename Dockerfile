# drape_fenicsx on Debian unstable with Debian's own DOLFINx 0.11 build (no dolfinx_solver module:
# drape_fenicsx/_backend.py falls back to the system build). mpi-default-bin provides mpirun
# for Debian's default MPI, the one python3-mpi4py and python3-dolfinx are built against.
FROM debian:unstable-slim
ENV DEBIAN_FRONTEND=noninteractive OMP_NUM_THREADS=1 PYVISTA_OFF_SCREEN=true \
    OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-dolfinx python3-gmsh python3-pyvista python3-scipy python3-matplotlib \
        python3-tqdm python3-pydantic python3-markdown python3-numba python3-pip python3-pytest mpi-default-bin \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /work
COPY . /opt/drape_fenicsx
# meshio is not packaged for every Debian architecture: take it from PyPI if missing; adios2
# (reading the fields_*.bp series in Python) likewise. .dockerignore keeps .venv/ and results/ out.
RUN pip install --no-deps --break-system-packages /opt/drape_fenicsx \
    && (python3 -c "import meshio" 2>/dev/null || pip install --break-system-packages meshio) \
    && (python3 -c "import adios2" 2>/dev/null || pip install --break-system-packages adios2)
CMD ["mpirun", "-n", "2", "python3", "/opt/drape_fenicsx/demos/double_dome.py", "20"]
