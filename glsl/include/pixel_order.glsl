// Tiled pixel order of the "no binning" baseline: 8x8 tiles row-major, pixels inside a
// tile in Morton order (CPU twin: render::camera::pixel_of_ray). Returns false for
// threads past the image in partial tiles.
#ifndef ESVO_PIXEL_ORDER_GLSL
#define ESVO_PIXEL_ORDER_GLSL
bool pixel_of_ray(uint ray, uint width, uint height, out uvec2 pixel) {
    uint tiles_x = (width + 7u) / 8u;
    uint tile = ray / 64u;
    uint within = ray % 64u;
    uint lx = (within & 1u) | ((within >> 1) & 2u) | ((within >> 2) & 4u);
    uint ly = ((within >> 1) & 1u) | ((within >> 2) & 2u) | ((within >> 3) & 4u);
    pixel = uvec2((tile % tiles_x) * 8u + lx, (tile / tiles_x) * 8u + ly);
    return pixel.x < width && pixel.y < height;
}
#endif
