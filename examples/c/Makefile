# The C and C++ programs of libstrajnet (docs/c.md). `make -C examples/c` builds the library
# with cargo (the `capi` feature, as a cdylib and a staticlib), then:
#   run     C,   a forward pass on a safetensors input file   (shared library, found by rpath)
#   misuse  C,   the interface's contract, tested              (shared library, pthreads)
#   frame   C++, a frame built in code, occupancy at world points (static library)
# `make asan` builds run-asan, misuse-asan and frame-asan with AddressSanitizer (and its leak
# checker, LeakSanitizer).
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
CARGO ?= cargo
CARGO_TARGET_DIR ?= $(ROOT)/target
LIBDIR := $(CARGO_TARGET_DIR)/release
HEADER := $(ROOT)/include/strajnet.h

CC := cc
CXX := c++
CFLAGS ?= -O2 -g
CXXFLAGS ?= -O2 -g
WARNINGS := -Wall -Wextra -Werror
CPPFLAGS += -I$(ROOT)/include
# The absolute library directory as the run path: the programs find libstrajnet.so wherever
# they are started from, with no LD_LIBRARY_PATH.
SHARED := -L$(LIBDIR) -Wl,-rpath,$(LIBDIR) -lstrajnet
# What the Rust standard library and wgpu need from the system (`--print native-static-libs`).
STATIC := $(LIBDIR)/libstrajnet.a -lgcc_s -lutil -lrt -lpthread -lm -ldl
ASAN := -fsanitize=address -fno-omit-frame-pointer

.PHONY: all asan clean FORCE
all: run misuse frame
asan: run-asan misuse-asan frame-asan

# Cargo knows whether the library is up to date (a no-op when it is); make relinks the programs
# only when cargo has rewritten it.
$(LIBDIR)/libstrajnet.so $(LIBDIR)/libstrajnet.a &: FORCE
	cd $(ROOT) && $(CARGO) rustc --release --lib --no-default-features --features capi \
		--crate-type cdylib --crate-type staticlib

run: run.c $(HEADER) $(LIBDIR)/libstrajnet.so
	$(CC) -std=c11 $(CPPFLAGS) $(CFLAGS) $(WARNINGS) -o $@ $< $(SHARED)

misuse: misuse.c $(HEADER) $(LIBDIR)/libstrajnet.so
	$(CC) -std=c11 $(CPPFLAGS) $(CFLAGS) $(WARNINGS) -o $@ $< $(SHARED) -lpthread -lm

frame: frame.cpp $(HEADER) $(LIBDIR)/libstrajnet.a
	$(CXX) -std=c++17 $(CPPFLAGS) $(CXXFLAGS) $(WARNINGS) -o $@ $< $(STATIC)

%-asan: %.c $(HEADER) $(LIBDIR)/libstrajnet.so
	$(CC) -std=c11 $(CPPFLAGS) $(CFLAGS) $(ASAN) $(WARNINGS) -o $@ $< $(SHARED) -lpthread -lm

frame-asan: frame.cpp $(HEADER) $(LIBDIR)/libstrajnet.a
	$(CXX) -std=c++17 $(CPPFLAGS) $(CXXFLAGS) $(ASAN) $(WARNINGS) -o $@ $< $(STATIC)

clean:
	rm -f run misuse frame run-asan misuse-asan frame-asan
