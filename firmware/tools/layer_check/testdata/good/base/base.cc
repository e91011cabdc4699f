#include "base/base.h"

int base() { return 1; }
