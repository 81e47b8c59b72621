/*
 * mcsmatch.clique._kernel: exact maximum clique on a CSR graph (the "native" backend).
 *
 * Algorithm (see mcsmatch/clique/native.py for the measurements behind each choice):
 *   1. incumbent: `initial`, then greedy cliques grown from the highest-degree vertices, each
 *      on a local bitset graph of the start's neighbourhood (each step adds the candidate with
 *      the most candidate neighbours);
 *   2. k-core pruning against the incumbent (a vertex of a clique of size best + 1 has degree
 *      >= best), O(E): a queue of the vertices to drop up to QUEUE_PRUNE_MAX vertices,
 *      cache-friendly sweeps beyond (the same k-core either way);
 *   3. a greedy sequential colouring of the remaining graph (vertices by non-increasing
 *      degree), O(E); vertices sorted by colour. Vertex v at position i can only extend to a
 *      clique of size colour(v) among positions <= i (MCQ's top level, Tomita 2003), so only
 *      vertices whose colour exceeds the incumbent are branched on, from the highest colour down;
 *   4. per top-level vertex v (per-vertex decomposition): candidates N(v) among the earlier
 *      vertices; one vectorised round of core peeling (each candidate needs best - 1 neighbours
 *      among the candidates) with word popcounts over the global adjacency bitsets when they
 *      fit the memory budget (built when the first top-level vertex is searched, so a search
 *      settled by the colouring never builds them), else with a marker scan of the CSR rows
 *      (the same counts); the survivors, sorted by
 *      that count, become a small local bitset graph, peeled again and bounded by a greedy
 *      colouring;
 *   5. BBMC (San Segundo's bitset MCQ) on the local graph: colour sort bound, branching in
 *      decreasing colour order.
 * Side constraint: with `avoid` and `shared` > 0 at most `shared` avoid vertices in the clique
 * (candidates lose the avoid vertices once the path holds `shared` of them); `shared` == 0 is
 * handled by the caller (avoid vertices removed).
 * Anytime: the clock is read every 1024 nodes and at each top-level vertex; at the deadline the
 * best clique so far is returned with the colour of the current top-level vertex as the bound.
 * The GIL is released during the search.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef uint64_t word;

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
/* hardware popcount where the CPU has it, chosen at load time (the default x86-64 target has
 * no popcnt instruction and gcc's software popcount is several times slower) */
#define HOT __attribute__((target_clones("popcnt", "default")))
#else
#define HOT
#endif

static inline int popc(word x) { return __builtin_popcountll(x); }
static inline int ctz(word x) { return __builtin_ctzll(x); }

/* The clock of the deadline, per calling thread: CLOCK_MONOTONIC (wall) or, with
 * cpu_clock=True, CLOCK_THREAD_CPUTIME_ID (this thread's CPU time: the search runs in the
 * calling thread, so waiting for a core does not spend the limit; mcsmatch/_deadline.py). */
#if defined(__GNUC__) || defined(__clang__)
static __thread clockid_t deadline_clock = CLOCK_MONOTONIC;
#else
static clockid_t deadline_clock = CLOCK_MONOTONIC;
#endif

static double now(void)
{
    struct timespec ts;
    clock_gettime(deadline_clock, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef struct {
    /* graph */
    int64_t n;
    const int64_t *indptr;
    const int32_t *indices;
    const uint8_t *avoid; /* NULL: no side constraint */
    int shared;
    /* clock */
    double deadline;
    int timed_out;
    long long nodes;
    /* global adjacency bitsets (NULL when over the memory budget) */
    int64_t GW;
    word *G;
    word *Rv; /* GW words, scratch: candidate set of the current top-level vertex */
    int want_global;  /* the global bitsets fit the budget: built when the search needs them */
    double t_bits;    /* seconds spent building them */
    /* incumbent */
    int32_t *best;
    int best_size;
    int upper_cap;
    /* scratch over all vertices */
    int32_t *mark; /* -1, or a local index */
    int32_t *count;
    /* the local problem */
    int m, W;
    word *adj;
    size_t adj_cap;
    word *lavoid;
    size_t lavoid_cap;
    int any_avoid;
    int32_t *l2g;
    int32_t *path;
    int32_t top; /* global id of the top-level vertex, -1 for none */
    int base;    /* clique size before the local vertices (1 with a top vertex) */
    int too_large;
    long long local_problems;
    int greedy_timed; /* the greedy stops at the deadline (not the first start) */
} S;

/* ---------------------------------------------------------------------------------------- */
/* the local bitset graph over `cand` (global ids, m of them), in that order                  */
static int build_local(S *s, const int32_t *cand, int m)
{
    int W = (m + 63) / 64;
    size_t need = (size_t)m * (size_t)(W ? W : 1);
    if (need > s->adj_cap) {
        word *a = (word *)realloc(s->adj, need * sizeof(word));
        if (!a)
            return -1;
        s->adj = a;
        s->adj_cap = need;
    }
    if ((size_t)(W ? W : 1) > s->lavoid_cap) {
        word *a = (word *)realloc(s->lavoid, (size_t)(W ? W : 1) * sizeof(word));
        if (!a)
            return -1;
        s->lavoid = a;
        s->lavoid_cap = (size_t)(W ? W : 1);
    }
    s->m = m;
    s->W = W;
    memset(s->adj, 0, need * sizeof(word));
    memset(s->lavoid, 0, (size_t)(W ? W : 1) * sizeof(word));
    s->any_avoid = 0;
    for (int i = 0; i < m; i++) {
        s->l2g[i] = cand[i];
        if (s->avoid && s->avoid[cand[i]]) {
            s->lavoid[i >> 6] |= (word)1 << (i & 63);
            s->any_avoid = 1;
        }
    }
    if (s->G) {
        /* gather: bit j of local row i iff l2g[j] is set in the global row of l2g[i] */
        for (int i = 0; i < m; i++) {
            const word *g = s->G + (size_t)cand[i] * (size_t)s->GW;
            word *row = s->adj + (size_t)i * W;
            for (int j = 0; j < m; j++) {
                int32_t u = cand[j];
                if ((g[u >> 6] >> (u & 63)) & 1)
                    row[j >> 6] |= (word)1 << (j & 63);
            }
        }
    } else {
        for (int i = 0; i < m; i++)
            s->mark[cand[i]] = i;
        for (int i = 0; i < m; i++) {
            int32_t u = cand[i];
            word *row = s->adj + (size_t)i * W;
            for (int64_t e = s->indptr[u]; e < s->indptr[u + 1]; e++) {
                int32_t j = s->mark[s->indices[e]];
                if (j >= 0)
                    row[j >> 6] |= (word)1 << (j & 63);
            }
        }
        for (int i = 0; i < m; i++)
            s->mark[cand[i]] = -1;
    }
    return 0;
}

static void record(S *s, int size)
{
    int k = 0;
    if (s->top >= 0)
        s->best[k++] = s->top;
    for (int d = 0; k < size; d++)
        s->best[k++] = s->l2g[s->path[d]];
    s->best_size = size;
}

static HOT int count_words(const word *P, int W)
{
    int c = 0;
    for (int x = 0; x < W; x++)
        c += popc(P[x]);
    return c;
}

/* greedy sequential colouring of P (BBMC's colour sort; U, Q: W-word scratch): returns the
 * number of colours (an upper bound on the clique of P) and, when order is not NULL, appends
 * the vertices of colour >= kmin to order and their colours to col (*cnt of them), in
 * non-decreasing colour order */
static HOT int colour_sort(S *s, const word *P, word *U, word *Q, int kmin, int *order, int *col,
                           int *cnt)
{
    int W = s->W, k = 0, first = 0;
    memcpy(U, P, sizeof(word) * W);
    while (first < W && !U[first])
        first++;
    while (first < W) {
        k++;
        memset(Q, 0, sizeof(word) * first);
        memcpy(Q + first, U + first, sizeof(word) * (W - first));
        int keep = order && k >= kmin;
        for (int w = first; w < W; w++) {
            while (Q[w]) {
                int b = ctz(Q[w]);
                int v = w * 64 + b;
                Q[w] &= Q[w] - 1;
                U[w] &= ~((word)1 << b);
                const word *a = s->adj + (size_t)v * W;
                for (int x = w; x < W; x++)
                    Q[x] &= ~a[x];
                if (keep) {
                    order[*cnt] = v;
                    col[*cnt] = k;
                    (*cnt)++;
                }
            }
        }
        while (first < W && !U[first])
            first++;
    }
    return k;
}

/* BBMC: extend the current path (size vertices, na of them avoid vertices) within P */
static HOT void expand(S *s, word *P, int size, int na)
{
    s->nodes++;
    if (!(s->nodes & 1023) && now() > s->deadline) {
        s->timed_out = 1;
        return;
    }
    int W = s->W;
    int pc = count_words(P, W);
    int kmin = s->best_size - size + 1;
    int *order = (int *)malloc(sizeof(int) * 2 * (size_t)(pc ? pc : 1));
    word *U = (word *)malloc(sizeof(word) * 3 * (size_t)W);
    if (!order || !U) {
        free(order);
        free(U);
        s->timed_out = 1; /* out of memory: stop, not optimal */
        return;
    }
    int *col = order + pc;
    word *Q = U + W, *NP = Q + W;
    int cnt = 0;
    colour_sort(s, P, U, Q, kmin, order, col, &cnt);
    /* branch, highest colour first */
    for (int i = cnt - 1; i >= 0; i--) {
        if (size + col[i] <= s->best_size)
            break;
        int v = order[i];
        const word *a = s->adj + (size_t)v * W;
        int nna = na;
        int restrict_avoid = 0;
        if (s->any_avoid && ((s->lavoid[v >> 6] >> (v & 63)) & 1))
            nna++;
        if (s->any_avoid && nna >= s->shared)
            restrict_avoid = 1;
        word any = 0;
        for (int x = 0; x < W; x++) {
            word t = P[x] & a[x];
            if (restrict_avoid)
                t &= ~s->lavoid[x];
            NP[x] = t;
            any |= t;
        }
        s->path[size - s->base] = v;
        if (!any) {
            if (size + 1 > s->best_size)
                record(s, size + 1);
        } else {
            expand(s, NP, size + 1, nna);
        }
        if (s->timed_out)
            break;
        P[v >> 6] &= ~((word)1 << (v & 63));
    }
    free(order);
    free(U);
}

/* greedy clique in the local graph: each step the candidate with most candidate neighbours */
static HOT int greedy_local(S *s, int na, word *P)
{
    int W = s->W, m = s->m, size = s->base;
    memset(P, 0, sizeof(word) * W);
    for (int i = 0; i < m; i++)
        P[i >> 6] |= (word)1 << (i & 63);
    if (s->any_avoid && na >= s->shared)
        for (int x = 0; x < W; x++)
            P[x] &= ~s->lavoid[x];
    for (;;) {
        int bu = -1, bs = -1;
        for (int w = 0; w < W; w++) {
            word q = P[w];
            while (q) {
                int u = w * 64 + ctz(q);
                q &= q - 1;
                const word *a = s->adj + (size_t)u * W;
                int sc = 0;
                for (int x = 0; x < W; x++)
                    sc += popc(a[x] & P[x]);
                if (sc > bs) {
                    bs = sc;
                    bu = u;
                }
            }
        }
        if (bu < 0)
            break;
        s->path[size - s->base] = bu;
        size++;
        if (s->any_avoid && ((s->lavoid[bu >> 6] >> (bu & 63)) & 1))
            na++;
        const word *a = s->adj + (size_t)bu * W;
        for (int x = 0; x < W; x++) {
            P[x] &= a[x];
            if (s->any_avoid && na >= s->shared)
                P[x] &= ~s->lavoid[x];
        }
        if (s->greedy_timed && now() > s->deadline)
            break; /* a partial greedy clique is still a clique */
    }
    return size;
}

/* the local bitset graph is bounded by the memory budget */
static int local_fits(int m, size_t budget)
{
    size_t W = (size_t)(m + 63) / 64;
    return (size_t)m * W * sizeof(word) <= budget;
}

/* one vectorised core-peeling round: keep the candidates with >= need neighbours among cand */
static HOT int screen(S *s, int32_t *cand, int m, int need)
{
    if (need <= 0)
        return m;
    if (s->G) {
        int64_t GW = s->GW;
        int64_t lo = cand[0] >> 6, hi = cand[0] >> 6;
        for (int i = 0; i < m; i++) {
            int64_t w = cand[i] >> 6;
            s->Rv[w] |= (word)1 << (cand[i] & 63);
            if (w < lo)
                lo = w;
            if (w > hi)
                hi = w;
        }
        for (int i = 0; i < m; i++) {
            const word *g = s->G + (size_t)cand[i] * (size_t)GW;
            int c = 0;
            for (int64_t x = lo; x <= hi; x++)
                c += popc(g[x] & s->Rv[x]);
            s->count[cand[i]] = c;
        }
        for (int i = 0; i < m; i++)
            s->Rv[cand[i] >> 6] = 0;
    } else {
        for (int i = 0; i < m; i++)
            s->mark[cand[i]] = 0;
        for (int i = 0; i < m; i++) {
            int32_t u = cand[i];
            int c = 0;
            for (int64_t e = s->indptr[u]; e < s->indptr[u + 1]; e++)
                c += s->mark[s->indices[e]] == 0;
            s->count[u] = c;
        }
        for (int i = 0; i < m; i++)
            s->mark[cand[i]] = -1;
    }
    int k = 0;
    for (int i = 0; i < m; i++)
        if (s->count[cand[i]] >= need)
            cand[k++] = cand[i];
    return k;
}

static S *g_sort_state;
static int by_count_desc(const void *a, const void *b)
{
    int32_t x = *(const int32_t *)a, y = *(const int32_t *)b;
    int32_t cx = g_sort_state->count[x], cy = g_sort_state->count[y];
    if (cx != cy)
        return cx > cy ? -1 : 1;
    return x < y ? -1 : (x > y);
}

/* peel the local graph: drop vertices with fewer than need neighbours; P holds the survivors */
static HOT int local_peel(S *s, word *P, int need, int *deg)
{
    int W = s->W, m = s->m, alive = m;
    memset(P, 0, sizeof(word) * W);
    for (int i = 0; i < m; i++) {
        P[i >> 6] |= (word)1 << (i & 63);
        deg[i] = count_words(s->adj + (size_t)i * W, W);
    }
    int changed = 1;
    while (changed && alive) {
        changed = 0;
        for (int i = 0; i < m; i++) {
            if (((P[i >> 6] >> (i & 63)) & 1) && deg[i] < need) {
                P[i >> 6] &= ~((word)1 << (i & 63));
                alive--;
                changed = 1;
                const word *a = s->adj + (size_t)i * W;
                for (int w = 0; w < W; w++) {
                    word q = a[w] & P[w];
                    while (q) {
                        deg[w * 64 + ctz(q)]--;
                        q &= q - 1;
                    }
                }
            }
        }
    }
    return alive;
}

/* k-core against the incumbent: drop the vertices with fewer than k alive neighbours (a vertex
 * of a clique of size k + 1 has k), iterated. Sequential sweeps over the CSR rows with an alive
 * bitset (V / 8 bytes, cache resident), a vertex dropped as soon as it is seen (later vertices
 * of the sweep already see it gone), a row scan stopped at k alive neighbours; then one exact
 * pass for the degrees. Measured on a 1.2 million vertex graph (23 million entries) about 5x
 * faster than the queue-based peeling, whose random degree updates miss the cache. */
/* Below this many vertices the k-core is peeled with a queue (degrees exact at entry, as every
 * caller keeps them: O(V + E) once, its random degree updates stay in cache); above, the
 * sweeps below. Both leave the same vertices alive (the k-core is unique) and exact degrees. */
#define QUEUE_PRUNE_MAX 65536

static void core_prune(S *s, uint8_t *alive, word *ab, int32_t *deg, int k, int *removed)
{
    int64_t n = s->n;
    const int64_t *ip = s->indptr;
    const int32_t *ix = s->indices;
    if (k <= 0)
        return;
    int any = 0;
    for (int64_t v = 0; v < n; v++)
        if (alive[v] && deg[v] < k) {
            any = 1;
            break;
        }
    if (!any)
        return;
    int32_t *q = n <= QUEUE_PRUNE_MAX ? (int32_t *)malloc(sizeof(int32_t) * (size_t)n) : NULL;
    if (q) {
        int64_t head = 0, tail = 0;
        for (int64_t v = 0; v < n; v++)
            if (alive[v] && deg[v] < k) {
                alive[v] = 0;
                ab[v >> 6] &= ~((word)1 << (v & 63));
                q[tail++] = (int32_t)v;
            }
        while (head < tail) {
            int32_t v = q[head++];
            for (int64_t e = ip[v]; e < ip[v + 1]; e++) {
                int32_t u = ix[e];
                if (alive[u] && --deg[u] < k) {
                    alive[u] = 0;
                    ab[u >> 6] &= ~((word)1 << (u & 63));
                    q[tail++] = u;
                }
            }
        }
        *removed += (int)tail;
        free(q);
        return;
    }
    for (;;) {
        int64_t dropped = 0;
        for (int64_t v = 0; v < n; v++) {
            if (!alive[v])
                continue;
            int c = 0;
            if (deg[v] >= k)
                for (int64_t e = ip[v]; e < ip[v + 1] && c < k; e++)
                    c += (int)((ab[ix[e] >> 6] >> (ix[e] & 63)) & 1);
            if (c < k) {
                alive[v] = 0;
                ab[v >> 6] &= ~((word)1 << (v & 63));
                dropped++;
            }
        }
        *removed += (int)dropped;
        if (!dropped)
            break;
    }
    for (int64_t v = 0; v < n; v++) {
        if (!alive[v])
            continue;
        int c = 0;
        for (int64_t e = ip[v]; e < ip[v + 1]; e++)
            c += (int)((ab[ix[e] >> 6] >> (ix[e] & 63)) & 1);
        deg[v] = c;
    }
}

/* The global adjacency bitsets (V x GW words), built on first need: the greedy and the
 * screening read the CSR rows when they are absent, with the same result, so a search that
 * ends at the colouring bound never pays for them. On allocation failure they stay absent. */
static void build_global(S *s)
{
    if (!s->want_global || s->G)
        return;
    s->want_global = 0;
    double t = now();
    int64_t n = s->n;
    s->G = (word *)calloc((size_t)n * (size_t)s->GW, sizeof(word));
    s->Rv = (word *)calloc((size_t)s->GW, sizeof(word));
    if (!s->G || !s->Rv) {
        free(s->G);
        free(s->Rv);
        s->G = s->Rv = NULL;
        return;
    }
    for (int64_t v = 0; v < n; v++) {
        word *row = s->G + (size_t)v * (size_t)s->GW;
        for (int64_t e = s->indptr[v]; e < s->indptr[v + 1]; e++) {
            int32_t u = s->indices[e];
            row[u >> 6] |= (word)1 << (u & 63);
        }
    }
    s->t_bits = now() - t;
}

/* ---------------------------------------------------------------------------------------- */
typedef struct {
    int greedy_size, colours, top_level, screened, peeled, coloured_out, searched;
    int core_removed;
    double greedy_time, colour_time, search_time, prune_time;
    int64_t upper;
} Stats;

static int run(S *s, const int32_t *initial, int n_initial, int starts, size_t local_budget,
               Stats *st, int *optimal)
{
    int64_t n = s->n;
    const int64_t *ip = s->indptr;
    int rc = -1;
    uint8_t *alive = (uint8_t *)malloc((size_t)(n ? n : 1));
    int32_t *deg = (int32_t *)malloc(sizeof(int32_t) * (size_t)(n ? n : 1));
    int32_t *stack = (int32_t *)malloc(sizeof(int32_t) * (size_t)(n ? n : 1));
    int32_t *cand = (int32_t *)malloc(sizeof(int32_t) * (size_t)(n ? n : 1));
    int32_t *order = (int32_t *)malloc(sizeof(int32_t) * (size_t)(n ? n : 1));
    int32_t *colour = (int32_t *)malloc(sizeof(int32_t) * (size_t)(n ? n : 1));
    /* rank doubles as the colouring's stamp array, indexed by colour up to n + 1 */
    int32_t *rank = (int32_t *)malloc(sizeof(int32_t) * (size_t)(n + 2));
    int *ldeg = (int *)malloc(sizeof(int) * (size_t)(n ? n : 1));
    word *P = NULL, *U = NULL, *ab = NULL;
    if (!alive || !deg || !stack || !cand || !order || !colour || !rank || !ldeg)
        goto done;
    *optimal = 1;
    double t0 = now();
    for (int64_t v = 0; v < n; v++) {
        alive[v] = 1;
        deg[v] = (int32_t)(ip[v + 1] - ip[v]);
    }
    if (s->avoid && s->shared == 0) /* no avoid vertex admissible: remove them */
        for (int64_t v = 0; v < n; v++)
            if (s->avoid[v]) {
                alive[v] = 0;
                for (int64_t e = ip[v]; e < ip[v + 1]; e++)
                    deg[s->indices[e]]--;
            }
    s->best_size = n_initial;
    for (int i = 0; i < n_initial; i++)
        s->best[i] = initial[i];

    ab = (word *)calloc((size_t)(n / 64 + 1), sizeof(word));
    if (!ab)
        goto done;
    for (int64_t v = 0; v < n; v++)
        if (alive[v])
            ab[v >> 6] |= (word)1 << (v & 63);
#define CORE_PRUNE() core_prune(s, alive, ab, deg, s->best_size, &st->core_removed)
    CORE_PRUNE();
    /* 1. greedy incumbents from the highest-degree vertices */
    {
        int k = 0;
        for (int64_t v = 0; v < n; v++)
            if (alive[v])
                order[k++] = (int32_t)v;
        /* partial selection sort of the `starts` highest degrees (ties: lowest id) */
        int ns = starts < k ? starts : k;
        for (int a = 0; a < ns; a++) {
            int bi = a;
            for (int b = a + 1; b < k; b++)
                if (deg[order[b]] > deg[order[bi]] ||
                    (deg[order[b]] == deg[order[bi]] && order[b] < order[bi]))
                    bi = b;
            int32_t t = order[a];
            order[a] = order[bi];
            order[bi] = t;
        }
        for (int a = 0; a < ns; a++) {
            if (s->best_size >= s->upper_cap)
                break;
            if (a && now() > s->deadline)
                break;
            int32_t v = order[a];
            if (!alive[v] || deg[v] < s->best_size)
                continue;
            int m = 0;
            for (int64_t e = ip[v]; e < ip[v + 1]; e++)
                if (alive[s->indices[e]])
                    cand[m++] = s->indices[e];
            int na = s->avoid ? s->avoid[v] : 0;
            if (s->avoid && na >= s->shared) { /* v avoid and budget spent */
                int k2 = 0;
                for (int i = 0; i < m; i++)
                    if (!s->avoid[cand[i]])
                        cand[k2++] = cand[i];
                m = k2;
            }
            if (!local_fits(m, local_budget))
                continue;
            if (build_local(s, cand, m) < 0)
                goto done;
            free(P);
            P = (word *)malloc(sizeof(word) * (size_t)(s->W ? s->W : 1));
            if (!P)
                goto done;
            s->top = v;
            s->base = 1;
            s->greedy_timed = a > 0;
            int size = greedy_local(s, na, P);
            if (size > s->best_size)
                record(s, size);
            double tp = now();
            CORE_PRUNE();
            st->prune_time += now() - tp;
        }
        st->greedy_size = s->best_size;
    }
    st->greedy_time = now() - t0;
    if (s->best_size >= s->upper_cap) {
        st->upper = s->best_size;
        rc = 0;
        goto done;
    }
    {
        int64_t left = 0; /* vertices that may still be in a larger clique */
        for (int64_t v = 0; v < n; v++)
            left += alive[v];
        if (left <= s->best_size) { /* none: the core pruning proved the incumbent maximum */
            st->upper = s->best_size;
            rc = 0;
            goto done;
        }
    }
    if (now() > s->deadline) {
        *optimal = 0;
        st->upper = s->upper_cap;
        rc = 0;
        goto done;
    }
    /* 2. colour the remaining graph greedily, vertices by non-increasing degree */
    double t1 = now();
    int64_t k = 0;
    {
        int maxd = 0;
        for (int64_t v = 0; v < n; v++)
            if (alive[v] && deg[v] > maxd)
                maxd = deg[v];
        /* counting sort by degree, descending */
        int32_t *cnt = (int32_t *)calloc((size_t)maxd + 2, sizeof(int32_t));
        if (!cnt)
            goto done;
        for (int64_t v = 0; v < n; v++)
            if (alive[v])
                cnt[maxd - deg[v] + 1]++;
        for (int d = 1; d <= maxd + 1; d++)
            cnt[d] += cnt[d - 1];
        for (int64_t v = 0; v < n; v++)
            if (alive[v])
                stack[cnt[maxd - deg[v]]++] = (int32_t)v;
        free(cnt);
        for (int64_t v = 0; v < n; v++)
            if (alive[v])
                k++;
        /* colours: smallest not used by an already coloured neighbour (stamp array) */
        for (int64_t v = 0; v < n; v++)
            colour[v] = 0;
        int32_t *used = rank; /* scratch: used[c] == stamp marks colour c taken */
        for (int64_t i = 0; i <= k; i++)
            used[i] = -1;
        int maxc = 0;
        for (int64_t i = 0; i < k; i++) {
            int32_t v = stack[i];
            if (!(i & 1023) && now() > s->deadline) { /* no time for the colouring */
                *optimal = 0;
                st->upper = s->upper_cap;
                st->colour_time = now() - t1;
                rc = 0;
                goto done;
            }
            /* branch-free: an uncoloured neighbour stamps slot 0, which no colour reads */
            for (int64_t e = ip[v]; e < ip[v + 1]; e++)
                used[colour[s->indices[e]]] = (int32_t)i;
            int c = 1;
            while (used[c] == (int32_t)i)
                c++;
            colour[v] = c;
            if (c > maxc)
                maxc = c;
        }
        st->colours = maxc;
        /* stable counting sort by colour */
        int32_t *cc = (int32_t *)calloc((size_t)maxc + 2, sizeof(int32_t));
        if (!cc)
            goto done;
        for (int64_t i = 0; i < k; i++)
            cc[colour[stack[i]]]++;
        for (int c = 1; c <= maxc + 1; c++)
            cc[c] += cc[c - 1];
        for (int64_t i = 0; i < k; i++) {
            int32_t v = stack[i];
            order[cc[colour[v] - 1]++] = v;
        }
        free(cc);
        for (int64_t i = 0; i < k; i++)
            rank[order[i]] = (int32_t)i;
        for (int64_t i = 0; i < k; i++)
            if (colour[order[i]] > s->best_size)
                st->top_level++;
    }
    st->colour_time = now() - t1;
    /* 3. top level: from the highest colour down */
    double t2 = now();
    for (int64_t i = k - 1; i >= 0; i--) {
        int32_t v = order[i];
        int c = colour[v];
        if (c <= s->best_size)
            break;
        build_global(s); /* first vertex searched: the bitsets, if they fit (once) */
        if (now() > s->deadline) {
            s->timed_out = 1;
            st->upper = c;
            break;
        }
        int m = 0;
        for (int64_t e = ip[v]; e < ip[v + 1]; e++) {
            int32_t u = s->indices[e];
            if (alive[u] && rank[u] < i)
                cand[m++] = u;
        }
        int na = s->avoid ? s->avoid[v] : 0;
        if (s->avoid && na >= s->shared) {
            int k2 = 0;
            for (int j = 0; j < m; j++)
                if (!s->avoid[cand[j]])
                    cand[k2++] = cand[j];
            m = k2;
        }
        int need = s->best_size - 1; /* each of best others needs best - 1 neighbours in cand */
        if (m < s->best_size)
            continue;
        m = screen(s, cand, m, need);
        if (m < s->best_size) {
            st->screened++;
            continue;
        }
        g_sort_state = s;
        qsort(cand, (size_t)m, sizeof(int32_t), by_count_desc);
        if (!local_fits(m, local_budget)) {
            s->too_large++;
            *optimal = 0;
            continue;
        }
        if (build_local(s, cand, m) < 0)
            goto done;
        s->local_problems++;
        free(P);
        free(U);
        P = (word *)malloc(sizeof(word) * (size_t)(s->W ? s->W : 1));
        U = (word *)malloc(sizeof(word) * 2 * (size_t)(s->W ? s->W : 1));
        if (!P || !U)
            goto done;
        int alive_l = local_peel(s, P, need, ldeg);
        if (alive_l < s->best_size) {
            st->peeled++;
            continue;
        }
        if (colour_sort(s, P, U, U + s->W, 0, NULL, NULL, NULL) < s->best_size) {
            st->coloured_out++;
            continue;
        }
        st->searched++;
        s->top = v;
        s->base = 1;
        expand(s, P, 1, na);
        if (s->timed_out) {
            st->upper = c;
            break;
        }
    }
    st->search_time = now() - t2;
    if (s->timed_out)
        *optimal = 0;
    else if (*optimal)
        st->upper = s->best_size;
    else
        st->upper = s->upper_cap;
    rc = 0;
done:
    free(alive);
    free(deg);
    free(stack);
    free(cand);
    free(order);
    free(colour);
    free(rank);
    free(ldeg);
    free(P);
    free(U);
    free(ab);
    return rc;
}

/* A C-contiguous buffer of one of the formats in fmt (writable when asked), or -1 with a
 * TypeError naming the argument. */
static int get_buffer_as(PyObject *obj, Py_buffer *view, const char *fmt, Py_ssize_t itemsize,
                         const char *name, int writable)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return -1;
    if (view->itemsize != itemsize || (view->format && strchr(fmt, view->format[0]) == NULL)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a %scontiguous buffer of format %s", name,
                     writable ? "writable " : "", fmt);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

#define get_buffer(obj, view, fmt, itemsize, name) get_buffer_as(obj, view, fmt, itemsize, name, 0)
#define get_wbuffer(obj, view, fmt, itemsize, name) get_buffer_as(obj, view, fmt, itemsize, name, 1)

static PyObject *py_max_clique(PyObject *self, PyObject *args, PyObject *kwargs)
{
    static char *kwlist[] = {"n", "indptr", "indices", "initial", "avoid", "shared",
                             "time_limit", "upper_cap", "starts", "bitset_budget",
                             "local_budget", "cpu_clock", NULL};
    Py_ssize_t n;
    PyObject *o_indptr, *o_indices, *o_initial, *o_avoid;
    int shared = 0, upper_cap = 0, starts = 8;
    double time_limit = -1.0;
    Py_ssize_t bitset_budget = 0, local_budget = 0;
    int cpu_clock = 0;
    (void)self;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "nOOOOidiinn|p", kwlist, &n, &o_indptr,
                                     &o_indices, &o_initial, &o_avoid, &shared, &time_limit,
                                     &upper_cap, &starts, &bitset_budget, &local_budget,
                                     &cpu_clock))
        return NULL;
    deadline_clock = cpu_clock ? CLOCK_THREAD_CPUTIME_ID : CLOCK_MONOTONIC;
    Py_buffer b_indptr, b_indices, b_initial, b_avoid;
    int have_avoid = o_avoid != Py_None;
    if (get_buffer(o_indptr, &b_indptr, "lq", 8, "indptr") < 0)
        return NULL;
    if (get_buffer(o_indices, &b_indices, "i", 4, "indices") < 0) {
        PyBuffer_Release(&b_indptr);
        return NULL;
    }
    if (get_buffer(o_initial, &b_initial, "i", 4, "initial") < 0) {
        PyBuffer_Release(&b_indptr);
        PyBuffer_Release(&b_indices);
        return NULL;
    }
    if (have_avoid && get_buffer(o_avoid, &b_avoid, "B?", 1, "avoid") < 0) {
        PyBuffer_Release(&b_indptr);
        PyBuffer_Release(&b_indices);
        PyBuffer_Release(&b_initial);
        return NULL;
    }
    PyObject *result = NULL;
    if (b_indptr.len / 8 != n + 1 || (have_avoid && b_avoid.len != n)) {
        PyErr_SetString(PyExc_ValueError, "indptr must have n + 1 entries, avoid n");
        goto release;
    }
    S s;
    memset(&s, 0, sizeof(s));
    s.n = n;
    s.indptr = (const int64_t *)b_indptr.buf;
    s.indices = (const int32_t *)b_indices.buf;
    s.avoid = have_avoid ? (const uint8_t *)b_avoid.buf : NULL;
    s.shared = shared;
    s.upper_cap = upper_cap;
    s.top = -1;
    Stats st;
    memset(&st, 0, sizeof(st));
    int optimal = 0, rc = -1;
    size_t nn = (size_t)(n ? n : 1);
    s.best = (int32_t *)malloc(sizeof(int32_t) * (nn + 1));
    s.mark = (int32_t *)malloc(sizeof(int32_t) * nn);
    s.count = (int32_t *)malloc(sizeof(int32_t) * nn);
    s.l2g = (int32_t *)malloc(sizeof(int32_t) * nn);
    s.path = (int32_t *)malloc(sizeof(int32_t) * (nn + 1));
    int use_global = 0;
    double t_bits = 0.0;
    Py_BEGIN_ALLOW_THREADS
    double t0 = now();
    s.deadline = time_limit < 0 ? 1e300 : t0 + time_limit;
    if (s.best && s.mark && s.count && s.l2g && s.path) {
        for (Py_ssize_t i = 0; i < n; i++)
            s.mark[i] = -1;
        s.GW = (n + 63) / 64;
        /* global bitsets only when they fit the budget and, under a time limit, when building
         * them (~0.5 ns per byte to clear, ~2 ns per CSR entry, x4 for a loaded machine)
         * leaves most of the time to the search */
        double bytes = (double)n * (double)s.GW * (double)sizeof(word);
        double cost = 4.0 * (0.5e-9 * bytes + 2e-9 * (double)(b_indices.len / 4));
        if (n && bytes <= (double)bitset_budget && (time_limit < 0 || 4.0 * cost < time_limit))
            s.want_global = 1; /* built when the top-level search starts (build_global) */
        rc = run(&s, (const int32_t *)b_initial.buf, (int)(b_initial.len / 4), starts,
                 (size_t)local_budget, &st, &optimal);
        use_global = s.G != NULL;
        t_bits = s.t_bits;
    }
    Py_END_ALLOW_THREADS
    if (rc < 0) {
        PyErr_NoMemory();
    } else {
        PyObject *clique = PyList_New(s.best_size);
        if (clique) {
            for (int i = 0; i < s.best_size; i++)
                PyList_SET_ITEM(clique, i, PyLong_FromLong(s.best[i]));
            result = Py_BuildValue(
                "(NOL{s:i,s:i,s:i,s:i,s:i,s:i,s:i,s:i,s:L,s:L,s:i,s:O,s:d,s:d,s:d,s:d,s:d})",
                clique, optimal ? Py_True : Py_False, (long long)st.upper, "greedy_size",
                st.greedy_size, "core_removed", st.core_removed, "root_colours", st.colours,
                "high_colour_vertices", st.top_level, "screened", st.screened, "peeled",
                st.peeled, "coloured_out", st.coloured_out, "searched", st.searched, "nodes",
                s.nodes, "local_problems", s.local_problems, "local_too_large", s.too_large,
                "global_bitsets", use_global ? Py_True : Py_False, "bitset_time", t_bits,
                "greedy_time", st.greedy_time, "colour_time", st.colour_time, "search_time",
                st.search_time, "prune_time", st.prune_time);
        }
    }
    free(s.best);
    free(s.mark);
    free(s.count);
    free(s.l2g);
    free(s.path);
    free(s.G);
    free(s.Rv);
    free(s.adj);
    free(s.lavoid);
release:
    PyBuffer_Release(&b_indptr);
    PyBuffer_Release(&b_indices);
    PyBuffer_Release(&b_initial);
    if (have_avoid)
        PyBuffer_Release(&b_avoid);
    return result;
}

/* ============================================================================================
 * Association-graph construction helpers (mcsmatch.association): the point-point edge join
 * and the CSR assembly, the two steps that dominate building a graph. Both reproduce the
 * numpy code of mcsmatch/association.py exactly (same edges, same CSR); the tests compare.
 * ============================================================================================ */

/* first index in sorted a[0..n) with a[i] >= x (numpy searchsorted side="left") */
static inline Py_ssize_t lower_idx(const double *a, Py_ssize_t n, double x)
{
    Py_ssize_t lo = 0, hi = n;
    while (lo < hi) {
        Py_ssize_t mid = lo + (hi - lo) / 2;
        if (a[mid] < x)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

/* first index in sorted a[0..n) with a[i] > x (numpy searchsorted side="right") */
static inline Py_ssize_t upper_idx(const double *a, Py_ssize_t n, double x)
{
    Py_ssize_t lo = 0, hi = n;
    while (lo < hi) {
        Py_ssize_t mid = lo + (hi - lo) / 2;
        if (a[mid] <= x)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

/* point_edges(dr, ri, rj, lower, upper, dq, qk, ql, vid, fq, a, r, u, v) -> count
 *
 * For every ref pair p (distance dr[p], points ri[p] < rj[p]) and every query pair q with
 * lower[p] <= dq[q] <= upper[p] (dq sorted ascending) and |dr[p] - dq[q]| <= a + r (dr + dq) / 2,
 * the two edges (ri,qk)-(rj,ql) and (ri,ql)-(rj,qk), as vertex ids vid[ref * fq + query]; an
 * edge with an endpoint of id < 0 (a pruned or incompatible vertex) is skipped. With u and v
 * None only counts; else writes the edges into u, v (int32, at least `count` long). */
static PyObject *py_point_edges(PyObject *self, PyObject *args)
{
    PyObject *o[9], *o_u, *o_v;
    Py_ssize_t fq;
    double a, r;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOnddOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &fq, &a, &r, &o_u, &o_v))
        return NULL;
    static const char *fmts[9] = {"d", "i", "i", "d", "d", "d", "i", "i", "i"};
    static const Py_ssize_t sizes[9] = {8, 4, 4, 8, 8, 8, 4, 4, 4};
    static const char *names[9] = {"dr", "ri", "rj", "lower", "upper", "dq", "qk", "ql", "vid"};
    Py_buffer b[9], bu, bv;
    int nb = 0, have_out = o_u != Py_None;
    PyObject *result = NULL;
    for (; nb < 9; nb++)
        if (get_buffer(o[nb], &b[nb], fmts[nb], sizes[nb], names[nb]) < 0)
            goto release;
    if (have_out) {
        if (get_wbuffer(o_u, &bu, "i", 4, "u") < 0)
            goto release;
        if (get_wbuffer(o_v, &bv, "i", 4, "v") < 0) {
            PyBuffer_Release(&bu);
            goto release;
        }
    }
    Py_ssize_t np_ = b[0].len / 8, nq = b[5].len / 8, nvid = b[8].len / 4;
    if (b[1].len / 4 != np_ || b[2].len / 4 != np_ || b[3].len / 8 != np_ || b[4].len / 8 != np_
        || b[6].len / 4 != nq || b[7].len / 4 != nq || fq <= 0) {
        PyErr_SetString(PyExc_ValueError, "point_edges: inconsistent array lengths");
        goto release_out;
    }
    {
        const double *dr = b[0].buf, *lower = b[3].buf, *upper = b[4].buf, *dq = b[5].buf;
        const int32_t *ri = b[1].buf, *rj = b[2].buf, *qk = b[6].buf, *ql = b[7].buf;
        const int32_t *vid = b[8].buf;
        int32_t *u = have_out ? bu.buf : NULL, *v = have_out ? bv.buf : NULL;
        Py_ssize_t cap = have_out ? (bu.len < bv.len ? bu.len : bv.len) / 4 : 0;
        Py_ssize_t count = 0;
        int bad = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t p = 0; p < np_ && !bad; p++) {
            Py_ssize_t lo = lower_idx(dq, nq, lower[p]), hi = upper_idx(dq, nq, upper[p]);
            double d1 = dr[p];
            int64_t i = (int64_t)ri[p] * fq, j = (int64_t)rj[p] * fq;
            for (Py_ssize_t q = lo; q < hi; q++) {
                double d2 = dq[q];
                if (!(fabs(d1 - d2) <= a + r * (d1 + d2) / 2.0))
                    continue;
                int64_t k = qk[q], l = ql[q];
                if (i + k >= nvid || j + l >= nvid || i + l >= nvid || j + k >= nvid) {
                    bad = 1;
                    break;
                }
                int32_t e[4] = {vid[i + k], vid[j + l], vid[i + l], vid[j + k]};
                for (int t = 0; t < 4; t += 2) {
                    if (e[t] < 0 || e[t + 1] < 0)
                        continue;
                    if (u) {
                        if (count >= cap) {
                            bad = 2;
                            break;
                        }
                        u[count] = e[t];
                        v[count] = e[t + 1];
                    }
                    count++;
                }
            }
        }
        Py_END_ALLOW_THREADS
        if (bad == 1)
            PyErr_SetString(PyExc_IndexError, "point_edges: feature index outside vid");
        else if (bad == 2)
            PyErr_SetString(PyExc_ValueError, "point_edges: output arrays too short");
        else
            result = PyLong_FromSsize_t(count);
    }
release_out:
    if (have_out) {
        PyBuffer_Release(&bu);
        PyBuffer_Release(&bv);
    }
release:
    for (int t = 0; t < nb; t++)
        PyBuffer_Release(&b[t]);
    return result;
}

/* csr(n, u, v, indptr, indices): the symmetric CSR of the undirected edges (u[e], v[e]): row
 * counts, prefix sums, fill, rows sorted by a second counting pass (the
 * adjacency is symmetric). O(E + V); indptr int64 (n + 1), indices int32 (2 E). */
static PyObject *py_csr(PyObject *self, PyObject *args)
{
    Py_ssize_t n;
    PyObject *o_u, *o_v, *o_ip, *o_ix;
    (void)self;
    if (!PyArg_ParseTuple(args, "nOOOO", &n, &o_u, &o_v, &o_ip, &o_ix))
        return NULL;
    Py_buffer bu, bv, bip, bix;
    if (get_buffer(o_u, &bu, "i", 4, "u") < 0)
        return NULL;
    if (get_buffer(o_v, &bv, "i", 4, "v") < 0) {
        PyBuffer_Release(&bu);
        return NULL;
    }
    if (get_wbuffer(o_ip, &bip, "lq", 8, "indptr") < 0) {
        PyBuffer_Release(&bu);
        PyBuffer_Release(&bv);
        return NULL;
    }
    if (get_wbuffer(o_ix, &bix, "i", 4, "indices") < 0) {
        PyBuffer_Release(&bu);
        PyBuffer_Release(&bv);
        PyBuffer_Release(&bip);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t m = bu.len / 4;
    if (bv.len / 4 != m || bip.len / 8 != n + 1 || bix.len / 4 != 2 * m) {
        PyErr_SetString(PyExc_ValueError, "csr: inconsistent array lengths");
        goto done;
    }
    {
        const int32_t *u = bu.buf, *v = bv.buf;
        int64_t *indptr = bip.buf;
        int32_t *indices = bix.buf;
        int bad = 0;
        int64_t *pos = (int64_t *)malloc(sizeof(int64_t) * (size_t)(n ? n : 1));
        int32_t *tmp = (int32_t *)malloc(sizeof(int32_t) * (size_t)(m ? 2 * m : 1));
        if (!pos || !tmp) {
            free(pos);
            free(tmp);
            PyErr_NoMemory();
            goto done;
        }
        Py_BEGIN_ALLOW_THREADS
        memset(indptr, 0, sizeof(int64_t) * (size_t)(n + 1));
        for (Py_ssize_t e = 0; e < m; e++) {
            if (u[e] < 0 || u[e] >= n || v[e] < 0 || v[e] >= n) {
                bad = 1;
                break;
            }
            indptr[u[e] + 1]++;
            indptr[v[e] + 1]++;
        }
        if (!bad) {
            for (Py_ssize_t i = 0; i < n; i++) {
                indptr[i + 1] += indptr[i];
                pos[i] = indptr[i];
            }
            /* pass 1: the rows, unsorted (tmp) */
            for (Py_ssize_t e = 0; e < m; e++) {
                tmp[pos[u[e]]++] = v[e];
                tmp[pos[v[e]]++] = u[e];
            }
            /* pass 2: the adjacency is symmetric, so reading row c of tmp lists every row that
             * holds c; visiting c in increasing order appends to each row in increasing order */
            for (Py_ssize_t i = 0; i < n; i++)
                pos[i] = indptr[i];
            for (Py_ssize_t c = 0; c < n; c++)
                for (int64_t x = indptr[c]; x < indptr[c + 1]; x++)
                    indices[pos[tmp[x]]++] = (int32_t)c;
        }
        Py_END_ALLOW_THREADS
        free(pos);
        free(tmp);
        if (bad)
            PyErr_SetString(PyExc_ValueError, "csr: vertex id out of range");
        else
            result = Py_None, Py_INCREF(Py_None);
    }
done:
    PyBuffer_Release(&bu);
    PyBuffer_Release(&bv);
    PyBuffer_Release(&bip);
    PyBuffer_Release(&bix);
    return result;
}

/* triangle_support(map_xy, indptr, nb, nd, scan_xy, nn, sd, k, a, r, flat_height, out)
 *
 * Local-triangle support of every candidate (map point m, scan point i), for the scan-to-map
 * graph (mcsmatch/map_association.py, which has the numpy version this reproduces): nb/nd are
 * each map point's neighbours and their distances (CSR rows indptr, any order); nn/sd
 * the k nearest scan neighbours of each scan point and their distances (S x k). out[m * S + i]
 * (int32, M x S) = the number of slot pairs (s1 < s2) for which two distinct neighbours b, c of
 * m have |m b| ~ |i nn[s1]|, |m c| ~ |i nn[s2]|, |b c| ~ |nn[s1] nn[s2]| (the association
 * graph's tolerance a + r (d1 + d2) / 2) and, unless the scan triangle is at most flat_height
 * high, the same turning direction. */
static inline int dist_ok(double d1, double d2, double a, double r)
{
    return fabs(d1 - d2) <= a + r * (d1 + d2) / 2.0;
}

static PyObject *py_triangle_support(PyObject *self, PyObject *args)
{
    PyObject *o[7], *o_out;
    Py_ssize_t k;
    double a, r, flat_h;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOndddO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &k, &a, &r, &flat_h, &o_out))
        return NULL;
    static const char *fmts[7] = {"d", "lq", "i", "d", "d", "i", "d"};
    static const Py_ssize_t sizes[7] = {8, 8, 4, 8, 8, 4, 8};
    static const char *names[7] = {"map_xy", "indptr", "nb", "nd", "scan_xy", "nn", "sd"};
    Py_buffer b[7], bo;
    int nb_ = 0;
    PyObject *result = NULL;
    for (; nb_ < 7; nb_++)
        if (get_buffer(o[nb_], &b[nb_], fmts[nb_], sizes[nb_], names[nb_]) < 0)
            goto release;
    if (get_wbuffer(o_out, &bo, "i", 4, "out") < 0)
        goto release;
    {
        Py_ssize_t M = b[0].len / 16, S = b[4].len / 16;
        const double *mxy = b[0].buf, *nd = b[3].buf, *sxy = b[4].buf, *sd = b[6].buf;
        const int64_t *indptr = b[1].buf;
        const int32_t *nbr = b[2].buf, *nn = b[5].buf;
        int32_t *out = bo.buf;
        if (b[1].len / 8 != M + 1 || b[2].len / 4 != b[3].len / 8 || k < 1
            || b[5].len / 4 != S * k || b[6].len / 8 != S * k || bo.len / 4 != M * S
            || (M && indptr[M] != b[2].len / 4)) {
            PyErr_SetString(PyExc_ValueError, "triangle_support: inconsistent array lengths");
            goto release_out;
        }
        int bad = 0;
        Py_ssize_t maxlen = 1;
        for (Py_ssize_t m = 0; m < M; m++)
            if (indptr[m + 1] - indptr[m] > maxlen)
                maxlen = (Py_ssize_t)(indptr[m + 1] - indptr[m]);
        Py_ssize_t *lo = (Py_ssize_t *)malloc(sizeof(Py_ssize_t) * (size_t)(2 * k));
        double *win = (double *)malloc(sizeof(double) * (size_t)(2 * S * k + 1));
        double *rowd = (double *)malloc(sizeof(double) * (size_t)maxlen);
        int32_t *rowb = (int32_t *)malloc(sizeof(int32_t) * (size_t)maxlen);
        if (!lo || !win || !rowd || !rowb) {
            free(lo);
            free(win);
            free(rowd);
            free(rowb);
            PyErr_NoMemory();
            goto release_out;
        }
        Py_ssize_t *hi = lo + k;
        const double slack = 1e-9;
        /* the distance window of every scan neighbour slot (the tolerance solved for d2) */
        for (Py_ssize_t x = 0; x < S * k; x++) {
            double d = sd[x];
            win[2 * x] = (d * (1.0 - r / 2.0) - a) / (1.0 + r / 2.0) - slack * (1.0 + d);
            win[2 * x + 1] = (d * (1.0 + r / 2.0) + a) / (1.0 - r / 2.0) + slack * (1.0 + d);
        }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t m = 0; m < M && !bad; m++) {
            int64_t r0 = indptr[m], r1 = indptr[m + 1];
            Py_ssize_t len = (Py_ssize_t)(r1 - r0);
            for (Py_ssize_t i = 0; i < S; i++)
                out[m * S + i] = 0;
            if (len < 2)
                continue;
            /* the row sorted by distance (insertion sort: rows are short) */
            for (Py_ssize_t x = 0; x < len; x++) {
                double dv = nd[r0 + x];
                int32_t bv = nbr[r0 + x];
                if (bv < 0 || bv >= M)
                    bad = 1;
                Py_ssize_t y = x - 1;
                while (y >= 0 && rowd[y] > dv) {
                    rowd[y + 1] = rowd[y];
                    rowb[y + 1] = rowb[y];
                    y--;
                }
                rowd[y + 1] = dv;
                rowb[y + 1] = bv;
            }
            if (bad)
                break;
            const double *rd = rowd;
            const int32_t *rb = rowb;
            double mx = mxy[2 * m], my = mxy[2 * m + 1];
            for (Py_ssize_t i = 0; i < S; i++) {
                const int32_t *ni = nn + i * k;
                const double *di = sd + i * k;
                int any = 0;
                const double *wi = win + 2 * i * k;
                double dlast = rd[len - 1];
                for (Py_ssize_t s = 0; s < k; s++) {
                    if (wi[2 * s] > dlast) {     /* beyond this map point's farthest neighbour */
                        lo[s] = hi[s] = 0;
                        continue;
                    }
                    lo[s] = lower_idx(rd, len, wi[2 * s]);
                    hi[s] = lo[s];
                    while (hi[s] < len && rd[hi[s]] <= wi[2 * s + 1])
                        hi[s]++;
                    any += hi[s] > lo[s];
                }
                if (any < 2)
                    continue;
                double ix = sxy[2 * i], iy = sxy[2 * i + 1];
                int32_t count = 0;
                for (Py_ssize_t s1 = 0; s1 < k; s1++) {
                    if (hi[s1] <= lo[s1])
                        continue;
                    int32_t j = ni[s1];
                    if (j < 0 || j >= S) {
                        bad = 1;
                        break;
                    }
                    double jx = sxy[2 * j] - ix, jy = sxy[2 * j + 1] - iy;
                    for (Py_ssize_t s2 = s1 + 1; s2 < k; s2++) {
                        if (hi[s2] <= lo[s2])
                            continue;
                        int32_t l = ni[s2];
                        if (l < 0 || l >= S) {
                            bad = 1;
                            break;
                        }
                        double lx = sxy[2 * l] - ix, ly = sxy[2 * l + 1] - iy;
                        double d_jl = sqrt((lx - jx) * (lx - jx) + (ly - jy) * (ly - jy));
                        double cross_s = jx * ly - jy * lx;
                        double dmax = di[s1] > di[s2] ? di[s1] : di[s2];
                        int check_sign = fabs(cross_s) / (dmax > 1e-12 ? dmax : 1e-12) > flat_h;
                        int found = 0;
                        for (Py_ssize_t x = lo[s1]; x < hi[s1] && !found; x++) {
                            if (!dist_ok(di[s1], rd[x], a, r))
                                continue;
                            int32_t bb = rb[x];
                            double bx = mxy[2 * bb] - mx, by = mxy[2 * bb + 1] - my;
                            for (Py_ssize_t y = lo[s2]; y < hi[s2]; y++) {
                                int32_t cc = rb[y];
                                if (cc == bb || !dist_ok(di[s2], rd[y], a, r))
                                    continue;
                                double cx = mxy[2 * cc] - mx, cy = mxy[2 * cc + 1] - my;
                                if (!dist_ok(d_jl, sqrt((cx - bx) * (cx - bx) + (cy - by) * (cy - by)), a, r))
                                    continue;
                                if (check_sign) {
                                    double cross_m = bx * cy - by * cx;
                                    if ((cross_s > 0) != (cross_m > 0) || cross_m == 0.0)
                                        continue;
                                }
                                found = 1;
                                break;
                            }
                        }
                        count += found;
                    }
                    if (bad)
                        break;
                }
                out[m * S + i] = count;
            }
        }
        Py_END_ALLOW_THREADS
        free(lo);
        free(win);
        free(rowd);
        free(rowb);
        if (bad)
            PyErr_SetString(PyExc_IndexError, "triangle_support: neighbour index out of range");
        else
            result = Py_None, Py_INCREF(Py_None);
    }
release_out:
    PyBuffer_Release(&bo);
release:
    for (int t = 0; t < nb_; t++)
        PyBuffer_Release(&b[t]);
    return result;
}

static PyMethodDef methods[] = {
    {"max_clique", (PyCFunction)(void (*)(void))py_max_clique, METH_VARARGS | METH_KEYWORDS,
     "max_clique(n, indptr, indices, initial, avoid, shared, time_limit, upper_cap, starts, "
     "bitset_budget, local_budget, cpu_clock=False) -> (clique, optimal, upper_bound, stats)"},
    {"point_edges", py_point_edges, METH_VARARGS,
     "point_edges(dr, ri, rj, lower, upper, dq, qk, ql, vid, fq, a, r, u, v) -> count"},
    {"csr", py_csr, METH_VARARGS, "csr(n, u, v, indptr, indices) -> None"},
    {"triangle_support", py_triangle_support, METH_VARARGS,
     "triangle_support(map_xy, indptr, nb, nd, scan_xy, nn, sd, k, a, r, flat_height, out)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Compiled maximum-clique kernel of mcsmatch.clique", -1,
                                    methods, NULL, NULL, NULL, NULL};

/* The kernel's interface version, exported as _kernel.VERSION: raise it with every change of
 * max_clique's arguments or results, together with KERNEL_VERSION in native.py, so that a build
 * from an older source (a checkout updated without reinstalling) is recognised.
 * 2: cpu_clock (stop 22); builds before it have no VERSION. */
#define MCS_KERNEL_VERSION 2

PyMODINIT_FUNC PyInit__kernel(void) {
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && PyModule_AddIntConstant(m, "VERSION", MCS_KERNEL_VERSION) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
