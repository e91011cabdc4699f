#pragma once

#include "base/base.h"
#include "top/top.h"

int mid();
