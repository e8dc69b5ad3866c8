#version 460
// Ballot binning (SortScope::Ballot, src/render/sort.rs): a subgroup-level regrouping of each
// block of (workgroup size x SORT_ITEMS) pairs with no radix sort and no global pass. Each key
// goes into one of BALLOT_BINS bins and the block is reordered by bin, stably (by bin, then by
// original position), in one dispatch and one trip through shared memory:
//
// 1. The bin. The bins are the BALLOT_BIN_BITS key bits (of the low `pc.bits` sorted bits)
//    ending at the highest bit at which any two keys of the block differ: bits
//    [shift, shift + BALLOT_BIN_BITS) with shift = max(msb(OR_i (key_i ^ key_0)) + 1 - BALLOT_BIN_BITS, 0).
//    All keys of the block agree above that bit, so the bin is a monotone function of the key
//    within the block: binning is the first, most significant step of an MSD radix sort, with
//    the digit placed where this block's keys actually vary. (Fixed top bits of the key would
//    put every key of most strategies into one bin: bounce keys are 1..6 of 8 bits, material
//    keys start with the material kind, bit-path keys with the instance.)
// 2. The rank within the subgroup. Each subgroup owns one contiguous chunk of gl_SubgroupSize x
//    SORT_ITEMS keys and walks it in SORT_ITEMS rounds of one key per lane, so (subgroup,
//    round, lane) order is index order. Per round and bin b, subgroupBallot(bin == b) gives the
//    lanes in b; subgroupBallotExclusiveBitCount is this lane's rank among them and
//    subgroupBallotBitCount advances the subgroup's running count of b (uniform registers: no
//    shared-memory atomics). This is the ballot ranking of the warp-level multisplit of
//    Ashkiani et al. 2016 ("GPU Multisplit", PPoPP) with one ballot per bin instead of one per
//    bin bit: with few bins the per-bin ballots give the subgroup's count of every bin at once,
//    so no leader lane has to update shared counters (as rank_block in sort_common.glsl does).
// 3. The offsets. Each subgroup's 16 counts go to shared memory, bin-major; one exclusive
//    workgroup scan over (bin, subgroup) gives where each subgroup's run of each bin starts.
// 4. The scatter: pairs are staged in bin order in shared memory and written back to the
//    block, in place, with contiguous (coalesced) stores.
//
// Needs full subgroups of gl_SubgroupSize lanes (sort.rs makes the workgroup a multiple of
// the subgroup size and, where the device has it, requires the size and full subgroups) and
// at most SORT_MAX_SUBGROUPS subgroups per workgroup.
#extension GL_GOOGLE_include_directive : require
#include "sort_common.glsl"

layout(set = 0, binding = 0) buffer Keys { uint keys_io[]; };
layout(set = 0, binding = 1) buffer Values { uint values_io[]; };

// 4 bits, 16 bins: 16 ballots per key in one pass, where the radix sort's ranking spends 9 per
// key and digit pass (36 for 32-bit keys). Mirrored by BALLOT_BIN_BITS in src/render/sort.rs.
#define BALLOT_BIN_BITS 4u
#define BALLOT_BINS 16u

// The block's pairs in bin order: keys in [0, n), values in [n, 2n).
shared uint stage[SORT_SMEM_WORDS];
// Per (bin, subgroup), bin-major: the subgroup's count of the bin, then its run's first position.
shared uint bin_offset[BALLOT_BINS * SORT_MAX_SUBGROUPS];
// OR over the block of (key ^ first key): the bits at which the block's keys differ.
shared uint block_diff;

// Block-local index of item r of this invocation: (subgroup, round, lane) order.
uint ballot_item(int r) {
    return (gl_SubgroupID * uint(SORT_ITEMS) + uint(r)) * gl_SubgroupSize + gl_SubgroupInvocationID;
}

void main() {
    uint tid = gl_LocalInvocationIndex;
    uint n = gl_WorkGroupSize.x * uint(SORT_ITEMS);
    uint start = gl_WorkGroupID.x * n;
    uint nvalid = block_valid(start, n);
    if (nvalid == 0u) {
        return;  // past the count: the whole workgroup leaves (uniform, before any barrier)
    }
    uint mask = pc.bits >= 32u ? 0xffffffffu : (1u << pc.bits) - 1u;
    uint nsg = gl_NumSubgroups;

    if (tid == 0u) {
        block_diff = 0u;
    }
    // Every read of the block happens before the first barrier, every write after the last:
    // the reorder is in place.
    uint first = keys_io[start] & mask;
    uint keys[SORT_ITEMS];
    uint values[SORT_ITEMS];
    uint diff = 0u;
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        uint i = ballot_item(r);
        bool valid = i < nvalid;
        keys[r] = valid ? keys_io[start + i] : 0u;
        values[r] = valid ? values_io[start + i] : 0u;
        diff |= valid ? (keys[r] & mask) ^ first : 0u;
    }
    diff = subgroupOr(diff);
    barrier();  // block_diff is zero
    if (subgroupElect()) {
        atomicOr(block_diff, diff);
    }
    barrier();
    uint d = block_diff;
    uint shift = d == 0u ? 0u : uint(max(findMSB(d) + 1 - int(BALLOT_BIN_BITS), 0));

    // 2. Rank within the subgroup, per bin, by ballots; `running[b]` is the subgroup's count of
    // bin b so far (the same on every lane).
    uint running[BALLOT_BINS];
    [[unroll]] for (uint b = 0u; b < BALLOT_BINS; ++b) {
        running[b] = 0u;
    }
    uint rank[SORT_ITEMS];
    uint bins[SORT_ITEMS];
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        bool valid = ballot_item(r) < nvalid;
        uint bin = ((keys[r] & mask) >> shift) & (BALLOT_BINS - 1u);
        uint rk = 0u;
        [[unroll]] for (uint b = 0u; b < BALLOT_BINS; ++b) {
            uvec4 lanes = subgroupBallot(valid && bin == b);
            if (bin == b) {
                rk = running[b] + subgroupBallotExclusiveBitCount(lanes);
            }
            running[b] += subgroupBallotBitCount(lanes);
        }
        rank[r] = rk;
        bins[r] = bin;
    }
    if (subgroupElect()) {
        [[unroll]] for (uint b = 0u; b < BALLOT_BINS; ++b) {
            bin_offset[b * nsg + gl_SubgroupID] = running[b];
        }
    }
    barrier();

    // 3. Exclusive scan of the counts in (bin, subgroup) order; each invocation owns `per`
    // consecutive entries (2 for 16 subgroups of 8 lanes, 1 for 8 of 32, some own none).
    uint entries = BALLOT_BINS * nsg;
    uint per = (entries + gl_WorkGroupSize.x - 1u) / gl_WorkGroupSize.x;
    uint e0 = tid * per;
    uint sum = 0u;
    for (uint k = 0u; k < per; ++k) {
        sum += e0 + k < entries ? bin_offset[e0 + k] : 0u;
    }
    uint total;
    uint offset = wg_exclusive_scan(sum, total);
    for (uint k = 0u; k < per; ++k) {
        if (e0 + k < entries) {
            uint v = bin_offset[e0 + k];
            bin_offset[e0 + k] = offset;
            offset += v;
        }
    }
    barrier();

    // 4. Stage in bin order, then write the block back contiguously.
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        if (ballot_item(r) < nvalid) {
            uint pos = bin_offset[bins[r] * nsg + gl_SubgroupID] + rank[r];
            stage[pos] = keys[r];
            stage[n + pos] = values[r];
        }
    }
    barrier();
    for (uint i = tid; i < nvalid; i += gl_WorkGroupSize.x) {
        keys_io[start + i] = stage[i];
        values_io[start + i] = stage[n + i];
    }
}
