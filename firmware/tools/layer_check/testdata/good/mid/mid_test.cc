#include "base/base.h"
#include "mid/mid.h"

int main() { return mid() == base() + 1 ? 0 : 1; }
