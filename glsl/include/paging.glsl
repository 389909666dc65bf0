// Software paging of the node pool (docs/STREAMING.md): the resident blocks lie in a pool
// of 8 KiB pages; `Table` maps each virtual page (the file's dword index / PAGE_DWORDS) to
// a physical page or, with PAGE_ABSENT_BIT, to the id of its absent block; `Reverse` maps
// each physical page back to its virtual page. Far pointers are followed in virtual dwords.
//
// The including shader declares `table[]`, `reverse_table[]`, `pc.page_count`,
// `pc.pool_pages`, `esvo_fault` and `void esvo_page_used(uint physical_page)` (called for
// every page a pointer resolves to) before including this file. Every index is checked:
// a bad one sets esvo_fault (the ray becomes a miss), never a read out of range.

#ifndef ESVO_PAGING_GLSL
#define ESVO_PAGING_GLSL

// Set when a pointer leads into an absent block; esvo_page_block names it.
bool esvo_page_absent = false;
uint esvo_page_block = 0u;

// The physical dword of virtual dword v (0 with a flag set when it has none).
uint esvo_page_translate(uint v) {
    uint page = v / PAGE_DWORDS;
    if (page >= pc.page_count) { esvo_fault = true; return 0u; }
    uint e = table[page];
    if ((e & PAGE_ABSENT_BIT) != 0u) {
        esvo_page_absent = true;
        esvo_page_block = e & ~PAGE_ABSENT_BIT;
        return 0u;
    }
    if (e >= pc.pool_pages) { esvo_fault = true; return 0u; }
    esvo_page_used(e);
    return e * PAGE_DWORDS + v % PAGE_DWORDS;
}

// Follow a pointer of `qwords` from the descriptor at physical dword `parent`.
uint esvo_page_follow(uint parent, uint qwords) {
    uint page = parent / PAGE_DWORDS;
    if (page >= pc.pool_pages) { esvo_fault = true; return 0u; }
    uint vpage = reverse_table[page];
    if ((vpage & PAGE_ABSENT_BIT) != 0u) { esvo_fault = true; return 0u; }
    return esvo_page_translate(vpage * PAGE_DWORDS + parent % PAGE_DWORDS + qwords * 2u);
}

#endif
