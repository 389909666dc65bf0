/* render.c: a C host that lends its own Vulkan device to esvo (C99).
 *
 *   render SCENE.esvo OUT.png WIDTH HEIGHT              borrowed device: the host's instance,
 *                                                       device, command buffer and image
 *   render --scene NAME:DEPTH OUT.png WIDTH HEIGHT      the same with a built-in scene
 *   render --standalone SCENE.esvo OUT.png WIDTH HEIGHT esvo's own device, one call
 *
 * With ESVO_VALIDATION=1 the host enables the Khronos validation layer and its own debug
 * messenger; any message it sees (also at vkDestroyDevice) makes the program fail.
 * Build: cc -std=c99 render.c -I../include -L<dir of libesvo_capi.so> -lesvo_capi -lvulkan
 */
#include "esvo.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int host_messages = 0;

static VKAPI_ATTR VkBool32 VKAPI_CALL on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                 VkDebugUtilsMessageTypeFlagsEXT type,
                                                 const VkDebugUtilsMessengerCallbackDataEXT *data,
                                                 void *user) {
    (void)severity;
    (void)type;
    (void)user;
    host_messages++;
    fprintf(stderr, "render: validation: %s\n", data && data->pMessage ? data->pMessage : "?");
    return VK_FALSE;
}

static void die(const char *what) {
    fprintf(stderr, "render: %s\n", what);
    exit(1);
}

static void vk_check(VkResult r, const char *call) {
    if (r != VK_SUCCESS) {
        fprintf(stderr, "render: %s failed (VkResult %d)\n", call, (int)r);
        exit(1);
    }
}

static void esvo_check(EsvoStatus s, const char *call) {
    if (s != ESVO_OK) {
        fprintf(stderr, "render: %s: %s: %s\n", call, esvo_status_name((int32_t)s), esvo_last_error_message());
        exit(1);
    }
}

/* ---- A minimal PNG writer: RGBA8, zlib "stored" blocks (no compression). ---- */

static uint32_t crc_table[256];

static void crc_init(void) {
    for (uint32_t n = 0; n < 256; n++) {
        uint32_t c = n;
        for (int k = 0; k < 8; k++) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        crc_table[n] = c;
    }
}

static uint32_t crc_update(uint32_t crc, const uint8_t *p, size_t n) {
    for (size_t i = 0; i < n; i++) crc = crc_table[(crc ^ p[i]) & 0xFF] ^ (crc >> 8);
    return crc;
}

static void put_be32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

static void write_chunk(FILE *f, const char *type, const uint8_t *data, uint32_t len) {
    uint8_t head[8];
    put_be32(head, len);
    memcpy(head + 4, type, 4);
    fwrite(head, 1, 8, f);
    if (len) fwrite(data, 1, len, f);
    uint32_t crc = crc_update(0xFFFFFFFFu, (const uint8_t *)type, 4);
    crc = crc_update(crc, data, len) ^ 0xFFFFFFFFu;
    uint8_t tail[4];
    put_be32(tail, crc);
    fwrite(tail, 1, 4, f);
}

static int write_png(const char *path, uint32_t w, uint32_t h, const uint8_t *rgba) {
    size_t row = (size_t)w * 4 + 1, raw_len = row * h;
    uint8_t *raw = malloc(raw_len);
    size_t blocks = raw_len / 65535 + 1;
    size_t z_len = 2 + raw_len + blocks * 5 + 4;
    uint8_t *z = malloc(z_len);
    if (!raw || !z) return 0;
    for (uint32_t y = 0; y < h; y++) {
        raw[y * row] = 0; /* filter: none */
        memcpy(raw + y * row + 1, rgba + (size_t)y * w * 4, (size_t)w * 4);
    }
    size_t o = 0;
    z[o++] = 0x78;
    z[o++] = 0x01;
    uint32_t a = 1, b = 0;
    for (size_t i = 0; i < raw_len; i++) {
        a = (a + raw[i]) % 65521;
        b = (b + a) % 65521;
    }
    size_t done = 0;
    do { /* stored blocks of at most 65535 bytes; the last one is marked final */
        size_t n = raw_len - done > 65535 ? 65535 : raw_len - done;
        z[o++] = (uint8_t)(done + n == raw_len);
        z[o++] = (uint8_t)n;
        z[o++] = (uint8_t)(n >> 8);
        z[o++] = (uint8_t)~n;
        z[o++] = (uint8_t)(~n >> 8);
        memcpy(z + o, raw + done, n);
        o += n;
        done += n;
    } while (done < raw_len);
    put_be32(z + o, (b << 16) | a);
    o += 4;
    FILE *f = fopen(path, "wb");
    if (!f) return 0;
    static const uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
    fwrite(sig, 1, 8, f);
    uint8_t ihdr[13];
    put_be32(ihdr, w);
    put_be32(ihdr + 4, h);
    ihdr[8] = 8;  /* bit depth */
    ihdr[9] = 6;  /* colour type: RGBA */
    ihdr[10] = 0; /* deflate */
    ihdr[11] = 0; /* adaptive filtering */
    ihdr[12] = 0; /* no interlace */
    write_chunk(f, "IHDR", ihdr, 13);
    write_chunk(f, "IDAT", z, (uint32_t)o);
    write_chunk(f, "IEND", NULL, 0);
    int ok = ferror(f) == 0;
    ok = (fclose(f) == 0) && ok;
    free(raw);
    free(z);
    return ok;
}

/* ---- The host's Vulkan objects. ---- */

static uint32_t find_memory(const VkPhysicalDeviceMemoryProperties *props, uint32_t bits,
                            VkMemoryPropertyFlags flags) {
    for (uint32_t i = 0; i < props->memoryTypeCount; i++)
        if ((bits & (1u << i)) && (props->memoryTypes[i].propertyFlags & flags) == flags) return i;
    die("no matching memory type");
    return 0;
}

static void barrier(VkCommandBuffer cmd, VkImage image, VkPipelineStageFlags src_stage,
                    VkAccessFlags src_access, VkImageLayout old_layout, VkPipelineStageFlags dst_stage,
                    VkAccessFlags dst_access, VkImageLayout new_layout) {
    VkImageMemoryBarrier b = {VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
    b.srcAccessMask = src_access;
    b.dstAccessMask = dst_access;
    b.oldLayout = old_layout;
    b.newLayout = new_layout;
    b.srcQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
    b.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
    b.image = image;
    b.subresourceRange.aspectMask = VK_IMAGE_ASPECT_COLOR_BIT;
    b.subresourceRange.levelCount = 1;
    b.subresourceRange.layerCount = 1;
    vkCmdPipelineBarrier(cmd, src_stage, dst_stage, 0, 0, NULL, 0, NULL, 1, &b);
}

static int render_borrowed(const char *scene_arg, int builtin, const char *out_path, uint32_t w,
                           uint32_t h) {
    const char *env = getenv("ESVO_VALIDATION");
    int validation = env && strcmp(env, "1") == 0;

    /* Instance: Vulkan 1.2, debug utils, and the validation layer when asked. */
    VkApplicationInfo app = {VK_STRUCTURE_TYPE_APPLICATION_INFO};
    app.pApplicationName = "esvo C host";
    app.apiVersion = VK_API_VERSION_1_2;
    const char *layers[] = {"VK_LAYER_KHRONOS_validation"};
    const char *exts[] = {VK_EXT_DEBUG_UTILS_EXTENSION_NAME};
    VkInstanceCreateInfo ici = {VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
    ici.pApplicationInfo = &app;
    ici.enabledExtensionCount = 1;
    ici.ppEnabledExtensionNames = exts;
    if (validation) {
        ici.enabledLayerCount = 1;
        ici.ppEnabledLayerNames = layers;
    }
    VkInstance instance;
    vk_check(vkCreateInstance(&ici, NULL, &instance), "vkCreateInstance");
    VkDebugUtilsMessengerEXT messenger = VK_NULL_HANDLE;
    PFN_vkCreateDebugUtilsMessengerEXT create_messenger =
        (PFN_vkCreateDebugUtilsMessengerEXT)vkGetInstanceProcAddr(instance, "vkCreateDebugUtilsMessengerEXT");
    PFN_vkDestroyDebugUtilsMessengerEXT destroy_messenger =
        (PFN_vkDestroyDebugUtilsMessengerEXT)vkGetInstanceProcAddr(instance, "vkDestroyDebugUtilsMessengerEXT");
    if (validation) {
        VkDebugUtilsMessengerCreateInfoEXT mci = {VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CREATE_INFO_EXT};
        mci.messageSeverity =
            VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT | VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
        mci.messageType = VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT;
        mci.pfnUserCallback = on_message;
        if (!create_messenger) die("vkCreateDebugUtilsMessengerEXT is missing");
        vk_check(create_messenger(instance, &mci, NULL, &messenger), "vkCreateDebugUtilsMessengerEXT");
    }

    /* Device: the first physical device, a compute queue, bufferDeviceAddress on. */
    uint32_t count = 1;
    VkPhysicalDevice physical;
    VkResult r = vkEnumeratePhysicalDevices(instance, &count, &physical);
    if ((r != VK_SUCCESS && r != VK_INCOMPLETE) || count == 0) die("no Vulkan device");
    VkQueueFamilyProperties families[16];
    uint32_t nfam = 16;
    vkGetPhysicalDeviceQueueFamilyProperties(physical, &nfam, families);
    uint32_t family = UINT32_MAX;
    for (uint32_t i = 0; i < nfam && family == UINT32_MAX; i++)
        if (families[i].queueFlags & VK_QUEUE_COMPUTE_BIT) family = i;
    if (family == UINT32_MAX) die("no compute queue");
    float priority = 1.0f;
    VkDeviceQueueCreateInfo qci = {VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
    qci.queueFamilyIndex = family;
    qci.queueCount = 1;
    qci.pQueuePriorities = &priority;
    VkPhysicalDeviceVulkan12Features v12 = {VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_VULKAN_1_2_FEATURES};
    v12.bufferDeviceAddress = VK_TRUE;
    VkDeviceCreateInfo dci = {VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
    dci.pNext = &v12;
    dci.queueCreateInfoCount = 1;
    dci.pQueueCreateInfos = &qci;
    VkDevice device;
    vk_check(vkCreateDevice(physical, &dci, NULL, &device), "vkCreateDevice");
    VkQueue queue;
    vkGetDeviceQueue(device, family, 0, &queue);
    VkPhysicalDeviceMemoryProperties mem;
    vkGetPhysicalDeviceMemoryProperties(physical, &mem);

    /* The host's image (RGBA8, storage) with a view, and a readback buffer. */
    VkImageCreateInfo ii = {VK_STRUCTURE_TYPE_IMAGE_CREATE_INFO};
    ii.imageType = VK_IMAGE_TYPE_2D;
    ii.format = VK_FORMAT_R8G8B8A8_UNORM;
    ii.extent.width = w;
    ii.extent.height = h;
    ii.extent.depth = 1;
    ii.mipLevels = 1;
    ii.arrayLayers = 1;
    ii.samples = VK_SAMPLE_COUNT_1_BIT;
    ii.tiling = VK_IMAGE_TILING_OPTIMAL;
    ii.usage = VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT;
    ii.initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;
    VkImage image;
    vk_check(vkCreateImage(device, &ii, NULL, &image), "vkCreateImage");
    VkMemoryRequirements req;
    vkGetImageMemoryRequirements(device, image, &req);
    VkMemoryAllocateInfo mai = {VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    mai.allocationSize = req.size;
    mai.memoryTypeIndex = find_memory(&mem, req.memoryTypeBits, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT);
    VkDeviceMemory image_memory;
    vk_check(vkAllocateMemory(device, &mai, NULL, &image_memory), "vkAllocateMemory");
    vk_check(vkBindImageMemory(device, image, image_memory, 0), "vkBindImageMemory");
    VkImageViewCreateInfo vci = {VK_STRUCTURE_TYPE_IMAGE_VIEW_CREATE_INFO};
    vci.image = image;
    vci.viewType = VK_IMAGE_VIEW_TYPE_2D;
    vci.format = VK_FORMAT_R8G8B8A8_UNORM;
    vci.subresourceRange.aspectMask = VK_IMAGE_ASPECT_COLOR_BIT;
    vci.subresourceRange.levelCount = 1;
    vci.subresourceRange.layerCount = 1;
    VkImageView view;
    vk_check(vkCreateImageView(device, &vci, NULL, &view), "vkCreateImageView");
    VkDeviceSize bytes = (VkDeviceSize)w * h * 4;
    VkBufferCreateInfo bci = {VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
    bci.size = bytes;
    bci.usage = VK_BUFFER_USAGE_TRANSFER_DST_BIT;
    VkBuffer readback;
    vk_check(vkCreateBuffer(device, &bci, NULL, &readback), "vkCreateBuffer");
    vkGetBufferMemoryRequirements(device, readback, &req);
    mai.allocationSize = req.size;
    mai.memoryTypeIndex = find_memory(&mem, req.memoryTypeBits,
                                      VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
    VkDeviceMemory readback_memory;
    vk_check(vkAllocateMemory(device, &mai, NULL, &readback_memory), "vkAllocateMemory");
    vk_check(vkBindBufferMemory(device, readback, readback_memory, 0), "vkBindBufferMemory");

    VkCommandPoolCreateInfo pci = {VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    pci.queueFamilyIndex = family;
    VkCommandPool pool;
    vk_check(vkCreateCommandPool(device, &pci, NULL, &pool), "vkCreateCommandPool");
    VkCommandBufferAllocateInfo cai = {VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    cai.commandPool = pool;
    cai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    cai.commandBufferCount = 1;
    VkCommandBuffer cmd;
    vk_check(vkAllocateCommandBuffers(device, &cai, &cmd), "vkAllocateCommandBuffers");
    VkFenceCreateInfo fci = {VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    VkFence fence;
    vk_check(vkCreateFence(device, &fci, NULL, &fence), "vkCreateFence");

    /* Lend the device to esvo. */
    EsvoBorrowedDevice lent;
    memset(&lent, 0, sizeof lent);
    lent.get_instance_proc_addr = vkGetInstanceProcAddr;
    lent.instance = instance;
    lent.physical_device = physical;
    lent.device = device;
    lent.queue_family_index = family;
    lent.queue = queue;
    lent.debug_utils = true;
    lent.enabled_features = esvo_required_features();
    EsvoContext *ctx = NULL;
    esvo_check(esvo_context_create_borrowed(&lent, &ctx), "esvo_context_create_borrowed");
    EsvoScene *scene = NULL;
    if (builtin) {
        char name[64];
        unsigned depth = 0;
        const char *colon = strchr(scene_arg, ':');
        size_t n = colon ? (size_t)(colon - scene_arg) : strlen(scene_arg);
        if (n >= sizeof name) die("scene name too long");
        memcpy(name, scene_arg, n);
        name[n] = 0;
        if (colon) depth = (unsigned)strtoul(colon + 1, NULL, 10);
        esvo_check(esvo_scene_create_builtin(ctx, name, depth, &scene), "esvo_scene_create_builtin");
    } else {
        esvo_check(esvo_scene_load(ctx, scene_arg, &scene), "esvo_scene_load");
    }
    EsvoCamera camera;
    esvo_check(esvo_scene_camera(scene, &camera), "esvo_scene_camera");
    EsvoFrameSettings settings;
    esvo_check(esvo_frame_settings_default(&camera, &settings), "esvo_frame_settings_default");
    EsvoRenderer *renderer = NULL;
    esvo_check(esvo_renderer_create(ctx, scene, w, h, settings.ao_rays, &renderer), "esvo_renderer_create");

    /* Record: host barrier, esvo's frame, host barrier and copy. */
    VkCommandBufferBeginInfo begin = {VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
    vk_check(vkBeginCommandBuffer(cmd, &begin), "vkBeginCommandBuffer");
    barrier(cmd, image, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, 0, VK_IMAGE_LAYOUT_UNDEFINED,
            VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, VK_ACCESS_SHADER_WRITE_BIT, VK_IMAGE_LAYOUT_GENERAL);
    esvo_check(esvo_renderer_record(renderer, scene, cmd, view, w, h, &settings), "esvo_renderer_record");
    barrier(cmd, image, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, VK_ACCESS_SHADER_WRITE_BIT, VK_IMAGE_LAYOUT_GENERAL,
            VK_PIPELINE_STAGE_TRANSFER_BIT, VK_ACCESS_TRANSFER_READ_BIT, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL);
    VkBufferImageCopy region;
    memset(&region, 0, sizeof region);
    region.imageSubresource.aspectMask = VK_IMAGE_ASPECT_COLOR_BIT;
    region.imageSubresource.layerCount = 1;
    region.imageExtent.width = w;
    region.imageExtent.height = h;
    region.imageExtent.depth = 1;
    vkCmdCopyImageToBuffer(cmd, image, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, readback, 1, &region);
    VkMemoryBarrier to_host = {VK_STRUCTURE_TYPE_MEMORY_BARRIER};
    to_host.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
    to_host.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
    vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &to_host, 0, NULL,
                         0, NULL);
    vk_check(vkEndCommandBuffer(cmd), "vkEndCommandBuffer");
    VkSubmitInfo submit = {VK_STRUCTURE_TYPE_SUBMIT_INFO};
    submit.commandBufferCount = 1;
    submit.pCommandBuffers = &cmd;
    vk_check(vkQueueSubmit(queue, 1, &submit, fence), "vkQueueSubmit");
    vk_check(vkWaitForFences(device, 1, &fence, VK_TRUE, 60ull * 1000 * 1000 * 1000), "vkWaitForFences");

    /* esvo's objects go first (the frame is done), then the host's. */
    esvo_check(esvo_context_check_validation(ctx), "esvo_context_check_validation");
    esvo_renderer_destroy(renderer);
    esvo_scene_destroy(scene);
    esvo_context_destroy(ctx);

    void *mapped = NULL;
    vk_check(vkMapMemory(device, readback_memory, 0, bytes, 0, &mapped), "vkMapMemory");
    int written = write_png(out_path, w, h, (const uint8_t *)mapped);
    vkUnmapMemory(device, readback_memory);

    vkDestroyFence(device, fence, NULL);
    vkDestroyCommandPool(device, pool, NULL);
    vkDestroyBuffer(device, readback, NULL);
    vkFreeMemory(device, readback_memory, NULL);
    vkDestroyImageView(device, view, NULL);
    vkDestroyImage(device, image, NULL);
    vkFreeMemory(device, image_memory, NULL);
    vkDestroyDevice(device, NULL);
    if (messenger) destroy_messenger(instance, messenger, NULL);
    vkDestroyInstance(instance, NULL);
    if (!written) die("cannot write the PNG");
    if (host_messages) {
        fprintf(stderr, "render: %d validation message(s)\n", host_messages);
        return 1;
    }
    return 0;
}

static int render_standalone(const char *path, const char *out_path, uint32_t w, uint32_t h) {
    size_t len = (size_t)w * h * 4;
    uint8_t *pixels = malloc(len);
    if (!pixels) die("out of memory");
    esvo_check(esvo_render_file_rgba8(path, NULL, w, h, pixels, len), "esvo_render_file_rgba8");
    int ok = write_png(out_path, w, h, pixels);
    free(pixels);
    if (!ok) die("cannot write the PNG");
    return 0;
}

int main(int argc, char **argv) {
    crc_init();
    int standalone = argc == 6 && strcmp(argv[1], "--standalone") == 0;
    int builtin = argc == 6 && strcmp(argv[1], "--scene") == 0;
    int shift = standalone || builtin;
    if (argc != 5 + shift) {
        fprintf(stderr, "usage: %s [--standalone] SCENE.esvo OUT.png WIDTH HEIGHT\n"
                        "       %s --scene NAME[:DEPTH] OUT.png WIDTH HEIGHT\n", argv[0], argv[0]);
        return 2;
    }
    const char *scene = argv[1 + shift], *out = argv[2 + shift];
    long w = strtol(argv[3 + shift], NULL, 10), h = strtol(argv[4 + shift], NULL, 10);
    if (w <= 0 || h <= 0 || w > 16384 || h > 16384) die("WIDTH and HEIGHT must be 1..16384");
    printf("esvo %s\n", esvo_version());
    if (standalone) return render_standalone(scene, out, (uint32_t)w, (uint32_t)h);
    return render_borrowed(scene, builtin, out, (uint32_t)w, (uint32_t)h);
}
