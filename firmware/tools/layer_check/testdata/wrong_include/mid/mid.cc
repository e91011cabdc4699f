#include "mid/mid.h"

int mid() { return base() + 1; }
