/* write kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps). */
#include <stdint.h>
