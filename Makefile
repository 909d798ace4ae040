# drape_fenicsx: `make demo` and `make test` create .venv on first use.
VENV    := .venv
PY      := $(VENV)/bin/python
MPIRUN  := $(VENV)/bin/mpirun
STAMP   := $(VENV)/.installed
NP      ?= 2
export OMP_NUM_THREADS := 1
export PYVISTA_OFF_SCREEN := true

.PHONY: venv demo demo-implicit demo-hemisphere test test-serial test-mpi benchmark benchmark-double-dome clean

venv: $(STAMP)

$(STAMP): requirements.txt pyproject.toml
	@test -x $(PY) || { PYBIN=$$(scripts/find_python.sh) && echo "creating $(VENV) with $$PYBIN" && $$PYBIN -m venv $(VENV); }
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	@touch $(STAMP)

# the default case: the double dome, [0/90/0] stack, full stroke, explicit scheme on 2 ranks.
# DD_H = element size in mm (README "Two commands" gives the cost of each size; DD_H=5 is the
# benchmark mesh). demo-implicit: the same case with the implicit (Newton) solver.
DD_H ?= 10
demo: $(STAMP)
	$(MPIRUN) -n $(NP) $(PY) demos/double_dome_explicit.py $(DD_H)

DD_IMPLICIT_H ?= 20
demo-implicit: $(STAMP)
	$(MPIRUN) -n $(NP) $(PY) demos/double_dome.py $(DD_IMPLICIT_H)

demo-hemisphere: $(STAMP)
	$(MPIRUN) -n $(NP) $(PY) demos/hemisphere.py

test: test-serial test-mpi

# the serial tests on TEST_WORKERS pytest-xdist workers (the tests that start mpirun themselves
# share the cores); TEST_WORKERS=0 runs them in this process
TEST_WORKERS ?= 2
test-serial: $(STAMP)
	$(PY) -m pytest -q -m "not mpi" -n $(TEST_WORKERS) --dist worksteal tests

test-mpi: $(STAMP)
	$(MPIRUN) -n 2 $(PY) -m pytest -q -m mpi --with-mpi tests

benchmark: $(STAMP)
	$(PY) benchmarks/hemisphere.py

# The double-dome benchmark on 2 ranks: 5 mm [0/90/0] and [45/90/45] explicit, the 10 mm implicit
# reference, the explicit 20/10/7.5/5 mm series (benchmarks/double_dome.py; about an hour).
# DD_BENCH_ARGS="--only 1" runs the 5 mm [0/90/0] explicit run alone.
DD_BENCH_ARGS ?=
benchmark-double-dome: $(STAMP)
	$(PY) benchmarks/double_dome.py $(DD_BENCH_ARGS)

clean:
	rm -rf results .pytest_cache
