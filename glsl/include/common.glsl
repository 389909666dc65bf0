// Shared helpers for every esvo kernel.
#ifndef ESVO_COMMON_GLSL
#define ESVO_COMMON_GLSL

// Packs four 8-bit channels (x lowest) into one word, as R8G8B8A8 bytes in memory.
uint esvo_pack_rgba8(uvec4 c) {
    c &= 0xFFu;
    return c.x | (c.y << 8) | (c.z << 16) | (c.w << 24);
}

#endif
