// Shared definitions of the radix-sort kernels (glsl/sort_*.comp, driven by src/render/sort.rs).
//
// The sort is the classic three-kernel "reduce, scan, scatter" LSD radix sort of Merrill &
// Grimshaw 2011 ("High Performance and Scalable Radix Sorting", Parallel Processing Letters 21(2))
// in the form Harada & Howes 2011 ("Introduction to GPU Radix Sort") describe: per block a digit
// histogram, an exclusive scan of all histograms in digit-major order, and a stable scatter that
// ranks each block's keys by digit. The in-block ranking uses subgroup ballots to find the lanes
// that share a digit ("warp-level multisplit", Ashkiani et al. 2016; the same match that Adinets &
// Merrill 2022, "Onesweep", use), so no per-key shared-memory atomics are needed.
//
// Everything here works for any power-of-two subgroup size from 4 to 128: ballots are uvec4s
// (128 bits) and the number of subgroups per workgroup is read at run time (gl_NumSubgroups).
// The Rust side picks the workgroup size from the device's subgroup size so that a workgroup has
// at most SORT_MAX_SUBGROUPS subgroups (the per-subgroup histograms must fit shared memory).

#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_arithmetic : require
// [[unroll]]: the per-key loops have constant trip counts; unrolled, their arrays stay in
// registers (lavapipe otherwise keeps them in memory and counts every iteration towards its
// loop limit).
#extension GL_EXT_control_flow_attributes : require

// 8-bit digits: 4 passes for 32-bit keys (CUB's and Onesweep's choice on current GPUs; 4-bit
// digits would halve the ranking work per pass but double the passes, i.e. the memory traffic).
#define SORT_DIGIT_BITS 8u
#define SORT_RADIX 256u
// Keys per invocation per block: a block is WG_SIZE * SORT_ITEMS keys. Harada & Howes process
// several keys per work item so that the per-block fixed costs (histogram, scans) amortise.
#define SORT_ITEMS 8
// Upper bounds the shared arrays are sized for (sort.rs checks the chosen sizes against them).
#define SORT_MAX_WG 256u
#define SORT_MAX_SUBGROUPS 16u
// One shared region of 4096 words serves first as per-subgroup digit counters (16 x 256) and then
// as the block's staging area for the scatter (2048 keys + 2048 values).
#define SORT_SMEM_WORDS 4096u

// The workgroup size, a specialization constant (id 0) that sort.rs sets.
layout(local_size_x_id = 0) in;

// Push constants of every sort kernel (16 bytes).
//   count:  most pairs to sort (what the dispatches are sized for); the pairs sorted are the
//           first sort_count() of them
//   shift:  first key bit of this pass's digit (global kernels); unused by the local kernel
//   bits:   digit bits of this pass (1..8) for the global kernels; the total key bits to sort
//           (1..32) for the local kernel
//   blocks: number of blocks (workgroups of the histogram and scatter kernels)
layout(push_constant) uniform SortPush { uint count; uint shift; uint bits; uint blocks; } pc;

// The number of pairs to sort as the GPU sees it: sort.rs writes it before the first dispatch,
// from the host (vkCmdFillBuffer) or from a counter a previous pass left in a buffer (a copy), so
// that a caller whose count only the GPU knows — the wavefront's live paths after compaction —
// sorts just those, with dispatches sized for the most it can be. Blocks past it do nothing.
layout(set = 0, binding = 6) readonly buffer SortCount { uint sort_live; };

uint sort_count() {
    return min(pc.count, sort_live);
}

// Pairs of the block starting at `start` that lie below the count (0 for a block past it).
uint block_valid(uint start, uint n) {
    uint count = sort_count();
    return start < count ? min(n, count - start) : 0u;
}

// Workgroup-wide exclusive scan; every invocation of the workgroup must call it (uniform control
// flow). A subgroup scan, then subgroup 0 scans the per-subgroup sums in chunks of its own size
// (so it works however many subgroups there are, e.g. 64 subgroups of 4).
shared uint scan_partials[SORT_MAX_WG];
shared uint scan_total;

uint wg_exclusive_scan(uint x, out uint total) {
    barrier();  // a previous call may still be reading scan_partials
    uint incl = subgroupInclusiveAdd(x);
    uint sum = subgroupAdd(x);
    if (subgroupElect()) {
        scan_partials[gl_SubgroupID] = sum;
    }
    barrier();
    if (gl_SubgroupID == 0u) {
        uint carry = 0u;
        for (uint base = 0u; base < gl_NumSubgroups; base += gl_SubgroupSize) {
            uint i = base + gl_SubgroupInvocationID;
            uint v = i < gl_NumSubgroups ? scan_partials[i] : 0u;
            uint e = subgroupExclusiveAdd(v);
            if (i < gl_NumSubgroups) {
                scan_partials[i] = carry + e;
            }
            carry += subgroupAdd(v);
        }
        if (subgroupElect()) {
            scan_total = carry;
        }
    }
    barrier();
    total = scan_total;
    return scan_partials[gl_SubgroupID] + incl - x;
}

// The lanes of this subgroup whose `valid` is true and whose digit equals this lane's, as a
// 128-bit ballot: one ballot per digit bit, keeping the lanes that agree on that bit. All lanes
// must call it (the ballots are collective); the result matters only on valid lanes.
uvec4 match_digit(uint digit, bool valid) {
    uvec4 m = subgroupBallot(valid);
    [[unroll]] for (uint b = 0u; b < SORT_DIGIT_BITS; ++b) {
        bool set = ((digit >> b) & 1u) != 0u;
        uvec4 bal = subgroupBallot(set);
        m &= set ? bal : ~bal;
    }
    return m;
}

uint popcount4(uvec4 m) {
    return uint(bitCount(m.x) + bitCount(m.y) + bitCount(m.z) + bitCount(m.w));
}

// Index of the lowest lane set in `m` (which must be non-zero).
uint lowest_lane(uvec4 m) {
    if (m.x != 0u) return uint(findLSB(m.x));
    if (m.y != 0u) return 32u + uint(findLSB(m.y));
    if (m.z != 0u) return 64u + uint(findLSB(m.z));
    return 96u + uint(findLSB(m.w));
}

// The digit of `key` at bit `shift`, `bits` wide (bits <= 8).
uint digit_of(uint key, uint shift, uint bits) {
    return (key >> shift) & ((1u << bits) - 1u);
}

// ---------------------------------------------------------------------------------------------
// Block ranking, shared by the global scatter and the local (in-block) sort.
#ifdef SORT_RANK

// Per-subgroup digit counters (row s = subgroup s, SORT_RADIX words), then the staging area.
shared uint smem[SORT_SMEM_WORDS];
// First block-local position of each digit after ranking (the block's own exclusive digit scan).
shared uint digit_start[SORT_RADIX];

// Keys per block (workgroup size times SORT_ITEMS).
uint block_keys() {
    return gl_WorkGroupSize.x * uint(SORT_ITEMS);
}

// Block-local index of item r of this invocation. Each subgroup owns one contiguous chunk of
// gl_SubgroupSize * SORT_ITEMS keys and walks it in SORT_ITEMS rounds of one key per lane, so
// (subgroup, round, lane) order is index order: this is what makes the ranking stable. Loads of
// one round are contiguous (coalesced).
uint item_index(int r) {
    return (gl_SubgroupID * uint(SORT_ITEMS) + uint(r)) * gl_SubgroupSize + gl_SubgroupInvocationID;
}

// Ranks the block's keys by digit (key >> shift, `bits` wide), stably: `pos[r]` is the position
// item r takes in the block sorted by that digit; items with item_index(r) >= nvalid are ignored
// (and their pos is meaningless). Leaves digit_start[] filled; smem is free when it returns.
void rank_block(uint keys[SORT_ITEMS], uint nvalid, uint shift, uint bits, out uint pos[SORT_ITEMS]) {
    uint nsg = gl_NumSubgroups;
    barrier();  // smem may still hold the caller's staging data
    for (uint i = gl_LocalInvocationIndex; i < nsg * SORT_RADIX; i += gl_WorkGroupSize.x) {
        smem[i] = 0u;
    }
    barrier();

    // 1. Within each subgroup: a running count per digit in the subgroup's own row. Per round,
    // the lanes sharing a digit (one ballot match) get consecutive ranks after the count so far;
    // the lowest of them then advances the count for all of them, so there is no atomic and no
    // contention however skewed the keys are.
    uint row = gl_SubgroupID * SORT_RADIX;
    uvec4 lt = gl_SubgroupLtMask;
    uint rank[SORT_ITEMS];
    uint dig[SORT_ITEMS];
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        bool valid = item_index(r) < nvalid;
        uint d = digit_of(keys[r], shift, bits);
        uvec4 peers = match_digit(d, valid);
        uint before = smem[row + d];
        subgroupBarrier();  // every lane has read the count before the leader changes it
        if (valid && gl_SubgroupInvocationID == lowest_lane(peers)) {
            smem[row + d] = before + popcount4(peers);
        }
        subgroupMemoryBarrierShared();
        subgroupBarrier();
        rank[r] = before + popcount4(peers & lt);
        dig[r] = d;
    }
    barrier();

    // 2. Exclusive scan of the counters in (digit, subgroup) order: digit d of subgroup s then
    // starts after every smaller digit and after digit d of every earlier subgroup. Each
    // invocation owns SORT_RADIX / workgroup-size consecutive digits.
    uint per = SORT_RADIX / gl_WorkGroupSize.x;
    uint d0 = gl_LocalInvocationIndex * per;
    uint sum = 0u;
    for (uint k = 0u; k < per; ++k) {
        for (uint s = 0u; s < nsg; ++s) {
            sum += smem[s * SORT_RADIX + d0 + k];
        }
    }
    uint total;
    uint running = wg_exclusive_scan(sum, total);
    for (uint k = 0u; k < per; ++k) {
        digit_start[d0 + k] = running;
        for (uint s = 0u; s < nsg; ++s) {
            uint v = smem[s * SORT_RADIX + d0 + k];
            smem[s * SORT_RADIX + d0 + k] = running;
            running += v;
        }
    }
    barrier();

    // 3. Position = where this subgroup's run of the digit starts + rank within the subgroup.
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        pos[r] = smem[row + dig[r]] + rank[r];
    }
    barrier();
}

#endif
