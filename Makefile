# `make demo` and `make test` work from a fresh clone with only Python 3.10+ and pip.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# A CPU build of torch; an unpinned `torch` pulls a multi-GB CUDA build.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.fancy123-installed
PLUGIN_FILES := $(wildcard plugins/*/pyproject.toml)
PLUGINS_STAMP := $(VENV)/.fancy123-plugins-installed

.PHONY: install demo test install-check bench gpu-check clean

# `make` (= `make install`): the core and every plugin package under plugins/, editable.
install: $(STAMP) $(PLUGINS_STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH_SPEC)"
	$(PY) -m pip install -q -e ".[test]"
	touch $@

demo: $(STAMP)
	$(VENV)/bin/fancy123 hydra.run.dir=outputs/demo
	@echo "demo: outputs/demo/mesh.glb, outputs/demo/report.png and outputs/demo/turntable.gif"

$(PLUGINS_STAMP): $(STAMP) $(PLUGIN_FILES)
	$(PY) -m pip install -q $(foreach f,$(PLUGIN_FILES),-e $(dir $(f)))
	touch $@

# Each plugins/<pkg>/ is a separate package (the backbone adapters, the example enhancer),
# installed as a third party's user would install one, so the tests exercise discovery.
test: $(STAMP) $(PLUGINS_STAMP)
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
