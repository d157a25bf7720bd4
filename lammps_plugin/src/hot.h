// pyrotsph: the hot loops compiled twice, for x86-64-v3 (AVX2, FMA) and for the portable
// baseline the plugin is built for; the dynamic loader picks the one the CPU can run (GCC's
// target_clones, an ifunc), so one build runs everywhere and fast where it can. The two differ
// by round-off (fused multiply-adds): a run is reproducible on one kind of CPU, not across kinds.
// Measured: the 10k default impact's SPH phase 8.1-8.6 s -> 7.3 s on 2 ranks (docs/performance.md);
// the gravity tree walk of its set-ups 21-27 ms -> 18-24 ms per evaluation (10k, 2 ranks).
#ifndef PYROTSPH_HOT_H
#define PYROTSPH_HOT_H

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && \
    !defined(PYROTSPH_NO_CLONES)
#define PYROTSPH_HOT __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define PYROTSPH_HOT
#endif

#endif
