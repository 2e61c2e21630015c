# calibtool — developer entry points. `make demo` and `make test` are all a newcomer needs.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# open3d's wheels link against these system libraries (Debian/Ubuntu package names).
SYSTEM_PACKAGES := libusb-1.0-0 libgl1 libgomp1
SYSTEM_SONAMES  := libusb-1.0.so.0 libGL.so.1 libgomp.so.1
DEMO_LOG ?= sample_logs/jeeves_room_fig8
DEMO_RUN ?= runs/demo
JOBS ?= 2

.PHONY: help venv system-deps test demo lint typecheck bench bench-io bench-sim bench-solve sample-logs grr-demo clean

help:
	@echo "make demo        create .venv, install calibtool, run it on a sample log"
	@echo "make test        run the test suite (what CI runs)"
	@echo "make lint        ruff"
	@echo "make typecheck   mypy on calibtool/"
	@echo "make bench       benchmarks under bench/ (figures into bench/results/)"
	@echo "make sample-logs regenerate sample_logs/ from configs/sim/scenarios/"
	@echo "make grr-demo    simulate a small Gauge R&R study, solve it (JOBS=$(JOBS)), report it (FORCE=1 to redo)"

# Detect missing system libraries; install them when root with apt, else say exactly what to run.
system-deps:
	@missing=""; i=1; for so in $(SYSTEM_SONAMES); do \
	  pkg=$$(echo $(SYSTEM_PACKAGES) | cut -d' ' -f$$i); i=$$((i+1)); \
	  ldconfig -p 2>/dev/null | grep -q "$$so" || missing="$$missing $$pkg"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing system libraries open3d needs:$$missing"; \
	    DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else \
	    echo "open3d needs system libraries that are missing:$$missing"; \
	    echo "install them with: sudo apt-get install -y$$missing"; exit 1; \
	  fi; \
	fi

$(BIN)/calibtool: pyproject.toml constraints.txt calibtool/io/_pointcloud2.c
	@$(MAKE) --no-print-directory system-deps
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[dev]'
	@$(BIN)/python -c 'import calibtool.io._pointcloud2' 2>/dev/null || { \
	  echo "note: the compiled PointCloud2 decoder was not built (no C compiler or Python headers);"; \
	  echo "      calibtool works, decoding with numpy. For faster log reading:"; \
	  echo "      sudo apt-get install -y gcc python3-dev && touch pyproject.toml && make venv"; }
	@touch $@

venv: $(BIN)/calibtool

test: venv
	$(BIN)/python -m pytest -q

demo: venv
	$(BIN)/calibtool inspect $(DEMO_LOG)
	$(BIN)/calibtool solve $(DEMO_LOG) --out $(DEMO_RUN) --force
	$(BIN)/calibtool compare $(DEMO_RUN) $(DEMO_LOG).truth.yaml
	@echo "report: $(DEMO_RUN)/report.html"

lint: venv
	$(BIN)/ruff check calibtool tests bench

typecheck: venv
	$(BIN)/mypy calibtool

bench: bench-io bench-sim bench-solve

bench-io: venv
	$(BIN)/python bench/bench_io.py

bench-sim: venv
	$(BIN)/python bench/bench_sim.py

bench-solve: venv
	$(BIN)/python bench/bench_accuracy.py
	$(BIN)/python bench/bench_solve.py

sample-logs: venv
	$(BIN)/python sample_logs/make_samples.py

grr-demo: venv
	$(BIN)/python bench/grr_demo.py --jobs $(JOBS) --out runs/grr_demo $(if $(FORCE),--force)

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache build *.egg-info runs
