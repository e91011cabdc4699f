#include "top/top.h"

#include "base/base.h"
#include "mid/mid.h"

int top() { return base() + mid(); }
