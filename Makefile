# cassette: the two commands are `make demo` and `make test`. Both provision what is missing first.
SHELL := /bin/bash
CARGO ?= cargo
DEPS := .deps
export MUJOCO_DYNAMIC_LINK_DIR := $(CURDIR)/$(DEPS)/mujoco/lib
TARGET := $(or $(CARGO_TARGET_DIR),target)
BIN := $(TARGET)/release/cassette
DEMO := datasets/demo
WORKERS ?= 2

.PHONY: deps build test demo bench jax-venv test-lerobot clean-demo

deps:
	@./scripts/deps.sh

build: deps
	$(CARGO) build --release

# The habits first (formatting, clippy's lints as errors, the fuzz targets compile), then the
# tests; the benches are compiled too (not run), so a change cannot silently break `make bench`.
test: deps
	$(CARGO) fmt --all --check
	$(CARGO) fmt --manifest-path fuzz/Cargo.toml --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings
	$(CARGO) check --release --manifest-path fuzz/Cargo.toml --target-dir $(TARGET)
	$(CARGO) test --release --workspace -- --test-threads=2
	$(CARGO) bench --workspace --no-run

# The main job end to end: collect speed-only (with its hardware-style MCAP logs) and turn-only
# with the apex expert and inspect them; convert the logs back into a hardware dataset with
# relabelled rewards, print the fidelity against the simulator's true rewards, mix hardware and
# simulation 30/70; then sanity-train BC, TD3 and TD3+BC on speed-only and print the verdict and
# where the learning curves are.
demo: build
	$(BIN) collect collectors/speed-only.toml --out $(DEMO)/speed-only --workers $(WORKERS) --force --hardware-log $(DEMO)/speed-only-logs
	$(BIN) collect collectors/turn-only.toml --out $(DEMO)/turn-only --workers $(WORKERS) --force
	$(BIN) inspect $(DEMO)/speed-only
	$(BIN) inspect $(DEMO)/turn-only
	$(BIN) log-info $(DEMO)/speed-only-logs/episode-000000.mcap
	$(BIN) convert $(DEMO)/speed-only-logs/*.mcap --recipe converters/cassie-ros2.toml --out $(DEMO)/speed-only-hw --truth $(DEMO)/speed-only --force
	$(BIN) convert $(DEMO)/speed-only-logs/*.mcap --recipe converters/cassie-imu.toml --out $(DEMO)/speed-only-imu --truth $(DEMO)/speed-only --force
	$(BIN) merge $(DEMO)/speed-only $(DEMO)/speed-only-hw --weights 0.7,0.3 --out $(DEMO)/mix --seed 1 --force
	$(BIN) validate $(DEMO)/speed-only --force
	$(BIN) evaluate $(DEMO)/speed-only/validation/bc.safetensors --dataset $(DEMO)/speed-only
	@echo "demo datasets: $(DEMO)/{speed-only,turn-only,speed-only-hw,speed-only-imu,mix}; logs: $(DEMO)/speed-only-logs"

# Hot-path benchmarks, each printing a ratio against its peer measured in the same run.
# The trainer bench's JAX peer (jax[cpu] + optax, ~300 MB) runs in .deps/jax-venv, made when
# missing; its PyTorch peer (~5 GB) only on demand: CASSETTE_BENCH_TORCH=1 make bench
bench: build jax-venv
	$(CARGO) bench --bench collect
	$(CARGO) bench --bench dataset
	CASSETTE_BENCH_JAX=1 $(CARGO) bench -p cassette-learn --bench train_updates
	$(CARGO) bench --bench replay_load
	$(CARGO) bench --bench hdf5
	$(CARGO) bench --bench mcap_decode
	$(CARGO) bench --bench envs
	$(CARGO) bench --bench estimator
	.deps/venv/bin/python benches/ray_sweep.py
	CASSETTE_BENCH_1GB=1 $(CARGO) bench --bench convert

# JAX peers: the bench's update and the reference TD3+BC trainer (benches/peers/td3bc_reference.py,
# which also reads HDF5 and evaluates in gymnasium).
JAX_VENV := .deps/jax-venv
jax-venv: $(JAX_VENV)/bin/python
$(JAX_VENV)/bin/python:
	python3 -m venv $(JAX_VENV)
	$(JAX_VENV)/bin/pip install --quiet "jax[cpu]" optax numpy h5py "gymnasium[mujoco]==1.4.0" "mujoco==3.17.0" \
	  || (rm -rf $(JAX_VENV); exit 1)

# LeRobot itself reading the LeRobot export (pulls torch, several GB, into .deps/bench-venv, the
# venv the trainer bench's PyTorch peer uses); not part of `make test`.
BENCH_VENV := .deps/bench-venv
test-lerobot: deps
	@test -x $(BENCH_VENV)/bin/python || python3 -m venv $(BENCH_VENV)
	@$(BENCH_VENV)/bin/python -c "import lerobot" 2>/dev/null || $(BENCH_VENV)/bin/pip install --quiet lerobot
	$(CARGO) test --release --test lerobot -- --ignored

clean-demo:
	rm -rf $(DEMO)
