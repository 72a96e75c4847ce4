# Quick start: `make demo` runs a stow in the pybullet cell, `make test` runs the suite.
# Both build .venv from nothing (pinned installs) on a fresh machine.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv items demo test test-slow system-deps bench affordance-table affordance-models recognition-data recognition-table recognition-model clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==24.3.1
	$(BIN)/python -m pip install --quiet -e '.[dev,realsense,ray]'
	touch $(STAMP)

# What some tests need from the system: libusb for pyrealsense2 (the RealSense tests on
# rs.software_device). Installed with apt-get where we run as root (as CI does); elsewhere
# those tests skip with a message. The browser tests install Chromium the same way.
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends libusb-1.0-0 >/dev/null) \
	      || echo "make: libusb-1.0-0 not installed; the RealSense tests will skip"; \
	  else echo "make: libusb-1.0-0 missing (apt-get install libusb-1.0-0); the RealSense tests will skip"; fi; \
	fi

# The ARC items' meshes, decimated, textured and decomposed for collisions, in the user's
# cache (docs/arc-items.md). Fast when the cache is there; about 30 s on 2 cores when not.
items: $(STAMP)
	-$(BIN)/pickfirst sim prepare-items --quiet

demo: $(STAMP) items
	$(BIN)/pickfirst run --deployment deployments/sim.toml

test: $(STAMP) system-deps items
	$(BIN)/python -m pytest -q

test-slow: $(STAMP) system-deps items
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python -m bench.run_all

# The baseline table (docs/datagen.md): a labelled sim test split of novel objects, then
# the geometric suction and grasp baselines against it, Table 2 layout.
AFFORDANCE_DATA ?= runs/affordance-data
affordance-table: $(STAMP)
	$(BIN)/pickfirst sim datagen --out $(AFFORDANCE_DATA) --split test --scenes 30 --seed 0 --workers 2 --overwrite
	$(BIN)/pickfirst eval affordances --data $(AFFORDANCE_DATA) --split test --out runs/affordance-table

# The affordance networks (docs/affordance-nets.md), from nothing: an ARC-item data set with
# the cameras' sensor model (train: known items and known-pool blobs; test: novel items),
# the suction and the grasp FCN trained on its train split, then Table 2 with every method
# and the physical column (each method's picks tried in the rebuilt test scenes), in one
# run. About 45 minutes on 2 idle CPU cores (16 datagen, ~18 suction, 6 grasp, 4 eval).
AFFORDANCE_NET_DATA ?= runs/affordance-arc
AFFORDANCE_MODELS ?= runs/affordance-models
DATAGEN_ARC = $(BIN)/pickfirst sim datagen --out $(AFFORDANCE_NET_DATA) --seed 2525 --workers 2 --object-set arc --camera-noise --overwrite --quiet
affordance-models: $(STAMP) items
	$(DATAGEN_ARC) --split train --scenes 48
	$(DATAGEN_ARC) --split test --scenes 16
	$(BIN)/pickfirst train affordances --kind suction --data $(AFFORDANCE_NET_DATA) --out $(AFFORDANCE_MODELS)/suction-fcn.pt --steps 4000 --seed 0
	$(BIN)/pickfirst train affordances --kind grasp --data $(AFFORDANCE_NET_DATA) --out $(AFFORDANCE_MODELS)/grasp-fcn.pt --steps 2000 --seed 0
	$(BIN)/pickfirst eval affordances --data $(AFFORDANCE_NET_DATA) --split test --suction-labels seal --physical \
	  --suction-model $(AFFORDANCE_MODELS)/suction-fcn.pt --grasp-model $(AFFORDANCE_MODELS)/grasp-fcn.pt --out $(AFFORDANCE_MODELS)/eval

# The recognition table (docs/recognition-data.md, docs/recognition-nets.md), from nothing: the
# data set (test: held ARC items; train: known ARC items and the generated pool), every row
# of the paper's Table 3 trained (the teacher first, each row from it), then all of them
# against all 40 catalog items in the paper's layout. About 2 hours on 2 CPU cores.
RECOGNITION_DATA ?= runs/recognition-data
RECOGNITION_MODELS ?= runs/recognition-models
RECOGNITION_ROWS := two-stage ge two-stream siamese
TRAIN_RECOGNITION = $(BIN)/pickfirst train recognition --data $(RECOGNITION_DATA) --seed 0
recognition-data: $(STAMP) items
	$(BIN)/pickfirst sim datagen --kind recognition --out $(RECOGNITION_DATA) --split test --samples-per-item 4 --seed 0 --overwrite --quiet
	$(BIN)/pickfirst sim datagen --kind recognition --out $(RECOGNITION_DATA) --split train --samples-per-item 4 --known-samples-per-item 30 --pool-items 1000 --seed 0 --overwrite --quiet

recognition-table: recognition-data
	$(TRAIN_RECOGNITION) --method nn --out $(RECOGNITION_MODELS)/nn.pt
	for m in $(RECOGNITION_ROWS); do \
	  $(TRAIN_RECOGNITION) --method $$m --teacher $(RECOGNITION_MODELS)/nn.pt --out $(RECOGNITION_MODELS)/$$m.pt || exit 1; \
	done
	$(BIN)/pickfirst eval recognition --data $(RECOGNITION_DATA) --out runs/recognition-table \
	  $(foreach m,nn siamese two-stream ge two-stage,--model $(RECOGNITION_MODELS)/$(m).pt)

# The model the tree uses by default (perception/models/recognition-two-stage.pt): the teacher and
# the two-stage recognizer of the table, copied into the package. About 30 minutes on 2 CPU cores.
recognition-model: recognition-data
	$(TRAIN_RECOGNITION) --method nn --out $(RECOGNITION_MODELS)/nn.pt
	$(TRAIN_RECOGNITION) --method two-stage --teacher $(RECOGNITION_MODELS)/nn.pt --out $(RECOGNITION_MODELS)/two-stage.pt
	cp $(RECOGNITION_MODELS)/two-stage.pt perception/models/recognition-two-stage.pt

clean:
	rm -rf $(VENV) runs .pytest_cache
