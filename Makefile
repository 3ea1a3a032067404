# `make demo` and `make test` work from a fresh clone with only Python 3.10+ and pip.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# A CPU build of torch; an unpinned `torch` pulls a multi-GB CUDA build.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.fancy123-installed

.PHONY: install demo test install-check bench gpu-check clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH_SPEC)"
	$(PY) -m pip install -q -e ".[test]"
	touch $@

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/fancy123 hydra.run.dir=outputs/demo
	@echo "demo: outputs/demo/mesh.glb and outputs/demo/report.png"

EXAMPLE_STAMP := $(VENV)/.fancy123-example-installed
$(EXAMPLE_STAMP): $(STAMP) plugins/fancy123-example/pyproject.toml
	$(PY) -m pip install -q -e plugins/fancy123-example
	touch $@

# The tests install the example plugin, as a third party's user would, to test discovery.
test: $(STAMP) $(EXAMPLE_STAMP)
	$(PY) -m pytest -q -n 2

# A non-editable install (`pip install .`) into a fresh venv finds its configs and the bundled
# scan: it runs the demo from another directory (a temporary one, removed afterwards).
install-check:
	set -e; d=$$(mktemp -d /tmp/fancy123-install-check.XXXXXX); trap 'rm -rf "$$d"' EXIT; \
	$(PYTHON) -m venv "$$d/venv"; \
	"$$d/venv/bin/python" -m pip install -q "$(TORCH_SPEC)"; \
	"$$d/venv/bin/python" -m pip install -q .; \
	cd "$$d" && venv/bin/fancy123 hydra.run.dir=demo progress=false; \
	test -s "$$d/demo/mesh.glb" && test -s "$$d/demo/report.png"; \
	echo "install-check: a non-editable install ran the demo"

bench: $(STAMP)
	$(PY) -m pip install -q -e ".[bench]"
	$(PY) benchmarks/renderer.py --json benchmarks/results/renderer.json
	$(PY) benchmarks/memory.py --json benchmarks/results/memory.json

# CUDA-path render tests and the renderer benchmark on CUDA (prints SKIP and exits 0 without a GPU).
gpu-check: $(STAMP)
	$(PY) benchmarks/gpu_check.py

clean:
	rm -rf outputs multirun .pytest_cache
